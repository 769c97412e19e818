"""Slice with the real CuraEngine (Debian's cura-engine) and the Ender 3 Pro definition."""

import os
import shutil
import subprocess

import slicecache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_DEFS = os.path.join(ROOT, ".cache", "cura", "usr", "share", "cura", "resources")

#: Cura's default quality for the machine ("Standard Quality" 0.2 mm) plus the paper's
#: adjustments: 50-60 % print speed, bridge settings on.
BASE = {
    "layer_height": "0.2",
    "speed_print": "30",
    "bridge_settings_enabled": "true",
    "infill_sparse_density": "20",
}


def definitions():
    return os.environ.get("MAGNETOPHORETIC_CURA_DEFINITIONS", DEFAULT_DEFS)


def available():
    return shutil.which("CuraEngine") is not None and os.path.isfile(
        os.path.join(definitions(), "definitions", "creality_ender3pro.def.json"))


def slice_models(models, out, groups=None, cache=True, **settings):
    """Slice the STL files `models` (one mesh group, or `groups` lists of files) into `out`; the
    same slice asked again is copied from the run's slice cache (`slicecache`) unless `cache` is False."""
    defs = definitions()
    env = dict(os.environ, CURA_ENGINE_SEARCH_PATH=os.pathsep.join(
        [os.path.join(defs, "definitions"), os.path.join(defs, "extruders")]))
    cmd = ["CuraEngine", "slice", "-j", os.path.join(defs, "definitions", "creality_ender3pro.def.json")]
    values = dict(BASE)
    values.update({k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in settings.items()})
    # the start/end G-code's {tokens} filled in as Cura's front end (and the plugin's slicer) does
    from octoprint_magnetophoretic.slicers.cura import expand, machine_settings

    known = dict(machine_settings(defs, "creality_ender3pro"), **values)
    for key in ("machine_start_gcode", "machine_end_gcode"):
        values.setdefault(key, expand(known.get(key, ""), known))
    for key, value in values.items():
        cmd += ["-s", "%s=%s" % (key, value)]
    # the models from paths named by their bytes: Cura writes the path into its ;MESH: lines
    groups = [slicecache.stage(group) for group in (groups or [models])]
    for i, group in enumerate(groups):
        if i:
            cmd.append("--next")  # a new mesh group (Cura front end: one per object "one at a time")
        for model in group:
            cmd += ["-l", model]
    cwd = os.path.dirname(os.path.abspath(groups[0][0]))

    def run(path):
        proc = subprocess.run(cmd + ["-o", path], env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              timeout=600)
        if proc.returncode != 0 or not os.path.isfile(path) or not os.path.getsize(path):
            raise RuntimeError("CuraEngine failed (%d): %s" % (proc.returncode, proc.stderr.decode()[-2000:]))
        return path

    if not cache:
        return run(out)
    definitions_digest = [slicecache.tree_digest(os.path.join(defs, sub)) for sub in ("definitions", "extruders")]
    key = slicecache.key_of(slicecache.slicer_identity("CuraEngine", ["--help"]), values, groups,
                            extra={"definition": "creality_ender3pro", "definitions": definitions_digest})
    return slicecache.cached(key, out, run)
