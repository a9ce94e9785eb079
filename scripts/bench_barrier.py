"""The simultaneous method's iteration counts over a fixed set of cases, for several option sets.

    python scripts/bench_barrier.py [--specs "mu_linear_decrease_factor=0.2;default"] [--cases all|robot]

Each spec is a comma-separated list of ``name=value`` solver options (``default``: none) for
:func:`casmbs.methods.simultaneous.solve`; every case is solved from its problem's start on its full
grid: the robot's Eq. (22) and Eq. (23), Eq. (22) on the growth grids of 165, 330, 660 and 1320 steps
(h = 0.66 s / steps, instants every 0.02 s, as ``bench_simultaneous.py --growth``), the four-bar's
``midpoints`` and the slider-crank's ``mid_deflection``. Prints one JSON line per solve (iterations,
mass, success, CPU seconds of the solve) and a table of the iterations per spec. Used for the choice of
``mu_linear_decrease_factor`` (module docstring of ``casmbs.methods.simultaneous``); set
``OPENBLAS_NUM_THREADS=1`` for the same conditions. A case that fails to converge costs its 200
iterations (minutes).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ROBOT = "problems/robot_2dof.py"
CASES = [(ROBOT, "eq22", {}), (ROBOT, "eq23", {})] + \
        [(ROBOT, "eq22", {"h": 0.66 / n, "output_dt": 0.02}) for n in (165, 330, 660, 1320)] + \
        [("problems/four_bar.py", "midpoints", {}), ("problems/slider_crank.py", "mid_deflection", {})]


class _Quiet:
    history: list = []

    def record(self, entry):
        pass

    def progress(self, message):
        pass


def label(path, form, sets) -> str:
    steps = f" {round(0.66 / sets['h'])} steps" if "h" in sets else ""
    return f"{Path(path).stem} {form}{steps}"


def main(argv=None) -> int:
    from casmbs.cli import load
    from casmbs.methods.simultaneous import solve

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--specs", default="mu_linear_decrease_factor=0.2;default")
    ap.add_argument("--cases", default="all", choices=("all", "robot"))
    args = ap.parse_args(argv)
    cases = CASES if args.cases == "all" else [c for c in CASES if c[0] == ROBOT]
    table = {}
    for spec in args.specs.split(";"):
        opts = {} if spec == "default" else dict(kv.split("=", 1) for kv in spec.split(","))
        opts.setdefault("solver", "ipopt")      # Ipopt's barrier (solver=auto would pick the condensed SQP)
        for path, form, sets in cases:
            _, pb = load(str(ROOT / path), sets, small=False)
            t0 = time.process_time()
            r = solve(pb, form, pb.design0, dict(opts), _Quiet())
            row = {"spec": spec, "case": label(path, form, sets), "iterations": r.iterations,
                   "mass_kg": round(r.mass_kg, 6), "success": r.success, "cpu_s": round(time.process_time() - t0, 2)}
            print(json.dumps(row), flush=True)
            table.setdefault(spec, []).append(f"{r.iterations}{'' if r.success else ' (failed)'}")
    print("\n| spec | " + " | ".join(label(*c) for c in cases) + " |")
    print("| --- |" + " --- |" * len(cases))
    for spec, its in table.items():
        print(f"| {spec} | " + " | ".join(its) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
