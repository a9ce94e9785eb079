"""Regenerate every figure and table of the README's "Measured results", one command after the other.

    python scripts/reproduce_readme.py [--out out/readme] [--only report,bench-nested,...] [--dry-run]
                                       [--list] [--with-tests]

Each step runs in a fresh interpreter from the repository root (``PYTHONPATH`` set to it), writes its
output to ``OUT/logs/<step>.log`` and, for the solves, its folder under ``OUT/``. ``--dry-run`` prints the
commands and the README section each one produces, and runs nothing. ``--list`` prints the step names.
At the end the script prints, for each README table, the file to read its numbers from.

The whole list takes about 1-2 hours on a loaded 2-core machine (the report alone 5-10 minutes; the simultaneous growth table, the 32 simultaneous starts and the every-step comparison most of the rest).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = "problems/robot_2dof.py"
EQSL_T1 = "45.40,32.76,37.99,26.83"            # paper Table 1, EQSL row (mm)


#: study steps whose README tables include unsuccessful cases (EQSL infeasible, one nested failure)
STUDIES = ("multistart", "pareto")


def steps(out: Path) -> list:
    """(name, README section, argv, output folder or None) in the order run."""
    py = sys.executable
    cli = [py, "-m", "casmbs.cli"]
    s = [
        ("report", "Measured results: Tables 1 and 2, their discussion, the convention check (tip held after T)",
         cli + ["report", "--out", str(out / "report")], out / "report"),
    ]
    for form in ("eq22", "eq23"):
        name = f"eqsl-epsilon-1e-4-{form}"
        s.append((name, f"Measured results: EQSL with a tighter Eq. (19) stop, {form}",
                  cli + ["solve", PROBLEM, "--formulation", form, "--method", "eqsl", "--solver-option",
                         "epsilon=1e-4", "--out", str(out / name)], out / name))
    s.append(("multistart", "Starts across the bounds: the local optima of Eq. (22) and Eq. (23), the landscape figure",
              cli + ["study", PROBLEM, "--formulation", "eq22,eq23", "--method", "nested", "--starts", "16",
                     "--workers", "2", "--out", str(out / "multistart")], out / "multistart"))
    s.append(("pareto", "Design studies: the Pareto fronts, EQSL against nested",
              cli + ["study", PROBLEM, "--formulation", "eq22,eq23", "--method", "eqsl,nested", "--sweep",
                     "limit=0.5mm:3mm:11", "--workers", "2", "--out", str(out / "pareto")], out / "pareto"))
    for n in (1, 2, 4):
        name = f"mesh-n_sub-{n}"
        s.append((name, "The simulator: mesh convergence",
                  cli + ["simulate", PROBLEM, "--design", EQSL_T1, "--set", f"n_sub={n}", "--out", str(out / name)],
                  out / name))
    s.append(("step-h-half", "The simulator: step convergence (h halved)",
              cli + ["simulate", PROBLEM, "--design", EQSL_T1, "--set", "h=0.00025", "--out", str(out / "step-h-half")],
              out / "step-h-half"))
    s += [
        ("bench-simulate", "The simulator: table (casmbs against Exudyn)",
         [py, "scripts/bench_simulate.py"], None),
        ("exudyn-curve", "The simulator: casmbs against Exudyn along the Eq. (22) curve",
         [py, "scripts/compare_exudyn_curve.py"], None),
        ("bench-nested", "The optimizers: table (Eq. 22)",
         [py, "scripts/bench_nested.py", "--methods", "nested,nested-fd,simultaneous,eqsl", "--rounds", "1"], None),
        ("bench-nested-eq23", "The optimizers: Eq. (23) bullet",
         [py, "scripts/bench_nested.py", "--formulation", "eq23", "--methods", "nested,nested-fd", "--rounds", "1"],
         None),
        ("bench-simultaneous", "The optimizers: the simultaneous method against nested on every shipped problem",
         [py, "scripts/bench_simultaneous.py", "--cases", "shipped", "--methods",
          "simultaneous,simultaneous-ipopt,nested", "--rounds", "2"], None),
        ("bench-barrier", "The optimizers: the simultaneous method's barrier decrease over 8 cases",
         [py, "scripts/bench_barrier.py", "--specs", "mu_linear_decrease_factor=0.2;default"], None),
        ("codesign", "The optimizers: structure and motion optimized together, figure",
         [py, "scripts/codesign_robot.py", "--no-nested"], None),
    ]
    s += [
        ("bench-simultaneous-growth", "The optimizers: the simultaneous method's growth with the steps, figure",
         [py, "scripts/bench_simultaneous.py", "--growth", "165,330,660,1320,2640", "--formulation", "eq22",
          "--methods", "simultaneous,simultaneous-ipopt,nested", "--figure", "docs/figures/simultaneous_growth.png"],
         None),
        ("bench-capability", "The optimizers: the limit at every step",
         [py, "scripts/bench_capability.py", "--methods", "simultaneous,simultaneous-ipopt,nested,nested:adjoint",
          "--figure", "docs/figures/every_step.png"], None),
        ("bench-gradients", "The optimizers: gradients for many design variables",
         [py, "scripts/bench_gradients.py", "--repeat", "5"], None),
        ("bench-forward40", "Element-wise designs: the 40-variable sensitivity build and Jacobian",
         [py, "scripts/bench_forward40.py"], None),
        ("bench-starts", "Starts across the bounds: nested and EQSL on three problems",
         [py, "scripts/bench_starts.py", "--problems", "robot-eq22,robot-eq23,four_bar-midpoints", "--starts", "16",
          "--methods", "nested,eqsl"], None),
        ("bench-starts-simultaneous", "Starts across the bounds: the simultaneous method on the robot",
         [py, "scripts/bench_starts.py", "--problems", "robot-eq23,robot-eq22", "--starts", "16",
          "--methods", "simultaneous"], None),
    ]
    for name, extra in (("elements-40-eq22", ["--formulation", "eq22"]),
                        ("elements-40-eq22_stress", ["--formulation", "eq22_stress", "--set", "allowable=25e6"])):
        s.append((name, "Element-wise designs: 40 variables",
                  cli + ["solve", PROBLEM, "--method", "nested", "--set", "design_elements=10", "--set",
                         "wall_design=true", *extra, "--out", str(out / name)], out / name))
    s.append(("slider-crank-simultaneous", "The mechanism library: the slider-crank by the simultaneous method",
              cli + ["solve", "problems/slider_crank.py", "--formulation", "mid_deflection", "--method",
                     "simultaneous", "--out", str(out / "slider-crank-simultaneous")], out / "slider-crank-simultaneous"))
    for form in ("eq22", "eq23"):
        s.append((f"check-gradients-{form}", "The optimizers: gradient check",
                  cli + ["check-gradients", PROBLEM, "--formulation", form], None))
    s.append(("tests", "Tests: count and wall time (only with --with-tests)", [py, "-m", "pytest", "-q"], None))
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/readme", help="folder of the results and logs (default out/readme)")
    ap.add_argument("--only", default="", help="comma-separated step names (default: all)")
    ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    ap.add_argument("--list", action="store_true", help="print the step names and exit")
    ap.add_argument("--with-tests", action="store_true", help="also run the test suite (minutes)")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    todo = steps(out)
    names = [t[0] for t in todo]
    if args.list:
        print("\n".join(names))
        return 0
    if args.only:
        want = [w.strip() for w in args.only.split(",") if w.strip()]
        unknown = [w for w in want if w not in names]
        if unknown:
            print(f"error: --only: unknown step(s) {unknown}; the steps are {names}", file=sys.stderr)
            return 2
        todo = [t for t in todo if t[0] in want]
    elif not args.with_tests:
        todo = [t for t in todo if t[0] != "tests"]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if not args.dry_run:
        try:
            (out / "logs").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"error: --out: cannot create the folder '{out}': {exc.strerror}", file=sys.stderr)
            return 2
    failed = []
    for name, section, cmd, folder in todo:
        shown = " ".join(Path(c).name if c == sys.executable else c for c in cmd)
        print(f"[{name}] {section}\n    {shown}", flush=True)
        if args.dry_run:
            continue
        t0 = time.perf_counter()
        log = out / "logs" / f"{name}.log"
        with log.open("w") as fh:
            rc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT).returncode
        print(f"    exit {rc}, {time.perf_counter() - t0:.0f} s, log {log}", flush=True)
        if rc != 0 and not (rc == 3 and name in STUDIES):    # a study exits 3 when some case did not succeed
            failed.append((name, rc))
    print("\nWhere each README table comes from:")
    print(f"  Tables 1 and 2 and the convention check: {out / 'report' / 'report.md'} (one result.json per case)")
    print(f"  EQSL with epsilon = 1e-4, the local optima: {out}/<step>/result.json (mass_kg, design_mm, kkt)")
    print(f"  mesh and step convergence: {out}/mesh-n_sub-N/summary.json, {out}/step-h-half/summary.json "
          f"(max_constraint_mm.eq22)")
    print(f"  the simulator, the optimizers, the gradient check: {out / 'logs'}/<step>.log")
    if failed:
        print(f"failed steps: {failed}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
