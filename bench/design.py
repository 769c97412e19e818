"""Benchmark of the design back end on the 60 mm Stanford bunny (not a test).

Stages measured so far: load and repair, the shell (M' and the wall) at two grid spacings.
Prints wall time, peak RSS growth, the worst offset deviation and the wall's triangle count.
Targets for the whole pipeline (issue): <= 10 s and <= 600 MB, worst screen >= 0.55 mm.
"""

import os
import resource
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
MODEL = os.path.join(os.path.dirname(ROOT), "shared", "models", "stanford-bunny.obj")


def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main():
    from geometry.load import load_model
    from geometry.shell import make_shell

    t = time.perf_counter()
    mesh, repairs = load_model(MODEL, size=60.0, up="y")
    print("load + repair   %5.2f s  peak RSS %4.0f MB  (%s; %d triangles)" % (time.perf_counter() - t, rss_mb(),
                                                                            ", ".join(repairs), len(mesh.faces)))
    for grid in (1.0, 0.7):
        t = time.perf_counter()
        shell = make_shell(mesh, depth=4.0, screen=0.6, grid=grid)
        dt = time.perf_counter() - t
        dev = shell.deviation
        print("shell grid %.1f  %5.2f s  peak RSS %4.0f MB  worst deviation M' %.3f mm, wall %.3f mm (p99 %.3f); "
              "wall %d triangles" % (grid, dt, rss_mb(), dev["outer"]["max"], dev["wall"]["max"], dev["wall"]["p99"],
                                     shell.wall.num_tri()))


if __name__ == "__main__":
    main()
