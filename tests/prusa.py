"""Slice with the real PrusaSlicer (Debian's prusa-slicer, its headless command line) for an
Ender 3 Pro: a 235 mm bed, Marlin 2, a 0.4 mm nozzle, objects labelled, the paper's slower speeds."""

import os
import shutil
import subprocess

import slicecache

#: Options for every slice (PrusaSlicer's own defaults otherwise), as `--key value` pairs.
BASE = {
    "bed-shape": "0x0,235x0,235x235,0x235",
    "center": "117.5,117.5",
    "gcode-flavor": "marlin2",
    "layer-height": "0.2",
    "first-layer-height": "0.2",
    "perimeter-speed": "30",
    "external-perimeter-speed": "25",
    "infill-speed": "40",
    "temperature": "200",
    "bed-temperature": "60",
    "first-layer-temperature": "200",
    "first-layer-bed-temperature": "60",
    "start-gcode": "G28 ; home all axes\\nG1 Z5 F5000 ; lift nozzle\\nM190 S[first_layer_bed_temperature]\\n"
                   "M109 S[first_layer_temperature]\\nG92 E0",
    "end-gcode": "M104 S0\\nM140 S0\\nG1 X0 Y200 F3000\\nM84",
}


def available():
    return shutil.which("prusa-slicer") is not None


def slice_models(models, out, label_objects=True, cache=True, **options):
    """Slice the STL files `models` (each one object) into `out`; `options` are PrusaSlicer's
    command-line options with underscores (retract_lift=0.4); True for a bare flag. The same slice
    asked again is copied from the run's slice cache (`slicecache`) unless `cache` is False."""
    values = dict(BASE)
    values.update({k.replace("_", "-"): v for k, v in options.items()})
    cmd = ["prusa-slicer", "--export-gcode", "--output", out]
    cmd.append("--gcode-label-objects" if label_objects else "--no-gcode-label-objects")
    for key, value in values.items():
        if value is True:
            cmd.append("--" + key)
        elif value is not False:
            cmd += ["--" + key, str(value).replace("\\n", "\n")]
    models = slicecache.stage(models)
    if len(models) > 1:
        cmd.append("--merge")  # one plate of several objects (else each file is its own job, one output)
    cmd += list(models)

    def run(path):
        argv = list(cmd)
        argv[argv.index("--output") + 1] = path
        proc = subprocess.run(argv, env=dict(os.environ, LANG="C.UTF-8"), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, timeout=600)
        if proc.returncode != 0 or not os.path.isfile(path) or not os.path.getsize(path):
            raise RuntimeError("PrusaSlicer failed (%d): %s" % (proc.returncode,
                                                                (proc.stdout + proc.stderr).decode()[-2000:]))
        return path

    if not cache:
        return run(out)
    options = [a for a in cmd[4:] if a not in models]  # all but the output path and the models
    key = slicecache.key_of(slicecache.slicer_identity("prusa-slicer", ["--help"]), options, [list(models)])
    return slicecache.cached(key, out, run)
