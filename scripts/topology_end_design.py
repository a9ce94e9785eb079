"""The end design step alone (casmbs/design/topology_final.py) on a stored topology run.

    CASMBS_COMPILE=1 python scripts/topology_end_design.py RESULT_DIR --out DIR [--search bisect|linear|screened]
                                                          [--resolution 0.025] [--final auto|on|off] [--no-careful]

RESULT_DIR is a ``scripts/bench_topology.py --out`` folder (read only): the problem is rebuilt from its
``result.json`` (``overrides``: grid, filter radius, ``x_min``, time grid; ``topology.ks_rho``) and
``final_design`` runs on the optimizer's physical densities (``density.npz`` ``x_phys``). Prints the levels
tried (level, mass, largest Eq. (22) deviation), the end design's mass, deviation, grey share, the careful
re-simulation, the dynamic simulations and the CPU time; writes ``DIR/end_design.json`` (and
``DIR/x_final.npy``). ``--search screened``: the ESLs of ``x_phys`` from one fast simulation of it (in the EQSL
route that is the route's re-simulation of its result, counted there; here ``esl_simulations``: 1), every
candidate screened statically (also without the mass term, ``screened_plain``, for comparison), the pick
simulated carefully.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def cpu_s() -> float:
    """CPU seconds of this process and its waited-for children (the C compiler)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def load_run(folder: Path) -> tuple[dict, np.ndarray]:
    """``result.json`` and the optimizer's physical densities of a bench_topology run folder."""
    res = json.loads((folder / "result.json").read_text())
    with np.load(folder / "density.npz") as z:
        if "x_phys" not in z:
            raise ValueError(f"{folder / 'density.npz'} has no x_phys (the optimizer's physical densities)")
        x_phys = np.array(z["x_phys"], dtype=float)
    return res, x_phys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="a bench_topology.py --out folder (result.json, density.npz)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--final", choices=("auto", "on", "off"), default="auto")
    ap.add_argument("--search", choices=("bisect", "linear", "screened"), default="bisect")
    ap.add_argument("--resolution", type=float, default=None, help="bisection step between levels (default 0.025)")
    ap.add_argument("--no-careful", action="store_true")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.topology_continuation import TopologyNLP
    from casmbs.design.topology_final import RESOLUTION, final_design, threshold
    from casmbs.errors import InputError

    try:
        res, x_phys = load_run(args.run)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {args.run}: {exc}", file=sys.stderr)
        return 2
    resolution = RESOLUTION if args.resolution is None else args.resolution
    over, ks_rho = res["overrides"], res["topology"]["ks_rho"]
    mod = load_problem_module(str(ROOT / "problems" / f"{res['problem']}.py"))
    c0, t0 = cpu_s(), time.perf_counter()
    try:
        problem = mod.build(**over)
        nlp = TopologyNLP(problem, "eq22", ks_rho)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    c_build, t_build = cpu_s() - c0, time.perf_counter() - t0
    if x_phys.size != problem.design0.size:
        print(f"error: x_phys has {x_phys.size} densities, the problem {problem.design0.size}", file=sys.stderr)
        return 2
    screen, plain = None, None
    try:
        if args.search == "screened":
            from casmbs.design.topology_eqsl import esl_screen
            screen = esl_screen(problem, "eq22", nlp.ev.sim, x_phys)          # one fast simulation: the ESLs
        fin = final_design(nlp, x_phys, mode=args.final, careful=not args.no_careful, search=args.search,
                           resolution=resolution, screen=screen)
        if screen is not None and fin["thresholded"]:
            plain = [{"level": r["level"], "static_max_measure": float(np.max(screen.measures(
                threshold(x_phys, r["level"], nlp.x_min), mass_correction=False)))}
                for r in fin["thresholded"]["screened"]]
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    c_end, t_end = cpu_s() - c0 - c_build, time.perf_counter() - t0 - t_build
    x_final = fin.pop("x_phys")
    if screen is not None:
        fin["esl_simulations"] = 1
        fin["screened_plain"] = plain
    doc = {"run": str(args.run), "overrides": over, "ks_rho": ks_rho, "search": args.search, "resolution": resolution,
           "limit_m": nlp.limit, "build_cpu_s": c_build, "build_wall_s": t_build, "end_cpu_s": c_end,
           "end_wall_s": t_end, "final": fin}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "end_design.json").write_text(json.dumps(doc, indent=1, default=float))
    np.save(args.out / "x_final.npy", x_final)
    _print(fin, nlp.limit, c_build, t_build, c_end, t_end)
    car = fin["careful"]
    end = fin["max_measure"] if car is None or car["failed"] is not None else car["max_measure"]
    return 0 if end <= nlp.limit * (1 + 1e-6) and (car is None or car["failed"] is None) else 1


def _print(fin: dict, limit: float, c_build, t_build, c_end, t_end) -> None:
    thr = fin["thresholded"]
    if thr and thr.get("screened"):
        plain = {r["level"]: r["static_max_measure"] for r in fin.get("screened_plain") or []}
        for r in thr["screened"]:
            no_mass = f" (without the mass term {1e3 * plain[r['level']]:.4f} mm)" if r["level"] in plain else ""
            print(f"screened {r['level']:.4g}: {r['mass']:.5f} kg, static max deviation "
                  f"{1e3 * r['static_max_measure']:.4f} mm{no_mass}")
    if thr:
        for t in thr["tried"]:
            print(f"level {t['level']:.4g}: {t['mass']:.5f} kg, max deviation {1e3 * t['max_measure']:.4f} mm"
                  f"{' (careful)' if t.get('careful') else ''}")
        print(f"thresholded at x_p >= {thr['level']:g} ({thr['search']}, feasible {thr['feasible']})")
    print(f"end design: {fin['mass']:.5f} kg, max deviation {1e3 * fin['max_measure']:.4f} mm (limit "
          f"{1e3 * limit:g} mm), grey {100 * fin['grey_share']:.2f} % (before {100 * fin['grey_share_before']:.2f} %)")
    car = fin["careful"]
    if car is not None:
        print(f"careful re-simulation: max deviation {1e3 * car['max_measure']:.4f} mm at t = {car['t_max']:g} s"
              f"{'' if car['failed'] is None else ' FAILED: ' + car['failed']}")
    esl = f" (and {fin['esl_simulations']} for the ESLs of the optimizer's design)" if "esl_simulations" in fin else ""
    print(f"dynamic simulations {fin['simulations']}{esl}; build {c_build:.0f} s CPU ({t_build:.0f} s wall), "
          f"end design {c_end:.0f} s CPU ({t_end:.0f} s wall)")


if __name__ == "__main__":
    sys.exit(main())
