"""The injector's hardware parts, each owning its G-code and its timing (as Klipper's extras own
theirs): `syringe` (the second tool: selection, steps, pushes, pulls, refills), `fork` (the
bistable needle mount), `dump` (the purge before the cells), `brush` (the nozzle wipe) and
`filament` (the FDM filament's retraction around a block).

Each function writes through a `writer.Writer` and takes the engine `Settings`; `render` composes
them into a block, `estimate` runs the same phases on a writer that only counts, and the plugin's
injector panel (`injector`) uses them with the head's position unknown.
"""
