"""The robot's link 2 as a density domain: minimum mass under Eq. (22) with Heaviside continuation (MMA).

    python scripts/bench_topology.py --nx 20 --ny 4 [--small] [--beta-max 32] [--every 15] [--final-iter 40]
                                     [--move 0.1] [--ks-rho 100] [--mma-option name=value ...] --out runs/topo20x4

problems/robot_topology.py with ``density_map=outside`` (the Model's variables are the physical
densities; the filter and the projection are applied by casmbs/design/topology_continuation.py, so a
new beta compiles nothing), MMA (casmbs/optim/mma.py) restarted at every beta. Prints one line per
iterate (stage, beta, mass, KS constraint, grey share, simulations) and the summary: mass (kg) beside
the tube's 0.4963 kg, the largest Eq. (22) deviation over the instants (mm), iterations, dynamic
simulations, adjoint gradients (EQSL: the dynamic ones, the KKT check's, and the static problems' multi-load-case
ones), the grey share (0.1 < x_p < 0.9), the end design (``--final``, its level search ``--final-search``: for the
EQSL route by default screened by the ESLs of the route's re-simulation, one careful simulation of the pick) and the
time; the EQSL cycles' lines carry the process's resident set (RSS); writes
``result.json`` (with a ``topology`` field), ``density.npz`` and ``density.png`` to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TUBE_LINK2_KG = 0.4963            # paper Table 1, link 2 (problems/robot_topology.py REFERENCE)


def cpu_s() -> float:
    """CPU seconds of this process and its waited-for children (the C compiler)."""
    import resource
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def rss_mb() -> float:
    """The process's resident set now (MB; /proc/self/status VmRSS, NaN where there is none)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def _number(text):
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nx", type=int, default=20)
    ap.add_argument("--ny", type=int, default=4)
    ap.add_argument("--small", action="store_true", help="the SMALL time grid (h 2 ms, up to 0.2 s)")
    ap.add_argument("--r-min", type=float, default=1.5, help="filter radius in element sizes (>= 1)")
    ap.add_argument("--beta0", type=float, default=1.0)
    ap.add_argument("--beta-max", type=float, default=32.0)
    ap.add_argument("--every", type=int, default=15, help="MMA iterations per beta at most")
    ap.add_argument("--final-iter", type=int, default=40, help="MMA iterations at beta_max")
    ap.add_argument("--move", type=float, default=0.1, help="MMA move limit in the physical densities")
    ap.add_argument("--no-scale-move", action="store_true", help="the move in x, not scaled by the projection's slope")
    ap.add_argument("--ks-rho", type=float, default=100.0)
    ap.add_argument("--constraint", choices=("log", "ratio"), default="log")
    ap.add_argument("--x-start", type=float, default=0.5)
    ap.add_argument("--x-min", type=float, default=None,
                    help="the void density (the lower bound of x_p; problem default 1e-3): a void's relative stiffness "
                         "is E_min + x_min^penal")
    ap.add_argument("--e-min", type=float, default=None,
                    help="SIMP's relative void stiffness E_min (problem default 1e-6; enters the compiled kernels)")
    ap.add_argument("--mma-option", action="append", default=[], help="name=value of casmbs/optim/mma.py")
    ap.add_argument("--route", choices=("nested", "eqsl"), default="nested",
                    help="nested: MMA on the dynamic problem; eqsl: system-level ESLs, a static density problem "
                         "per cycle")
    ap.add_argument("--max-cycles", type=int, default=10, help="EQSL cycles at most")
    ap.add_argument("--cycle-move", type=float, default=None,
                    help="EQSL: the largest change of a design variable in one cycle (a trust region; default none)")
    ap.add_argument("--static-iter", type=int, default=30,
                    help="EQSL: MMA iterations of a later cycle's static problem")
    ap.add_argument("--compare", type=Path, nargs=2, metavar=("NESTED", "EQSL"), default=None,
                    help="draw the two runs' densities (their --out folders) one above the other to --out/compare.png")
    ap.add_argument("--final", choices=("auto", "on", "off"), default="auto",
                    help="threshold the result to 0/1 (auto: when its grey share is above 5 %%), re-simulated")
    ap.add_argument("--no-kkt", action="store_true",
                    help="EQSL: skip the KKT check of the dynamic problem (its adjoint's build peaks at 9.2 GB at "
                         "100 x 20)")
    ap.add_argument("--final-search", choices=("bisect", "linear", "screened"), default=None,
                    help="the threshold level's search (casmbs/design/topology_final.py; default: screened for the "
                         "EQSL route, by the ESLs of its re-simulation, bisect for the nested one)")
    ap.add_argument("--no-careful", action="store_true", help="skip the careful stepper's re-simulation of the end design")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.compare is not None:
        return _compare(args.compare, args.out or Path("."))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.topology_continuation import Continuation, TopologyNLP, optimize_topology
    from casmbs.design.topology_final import GREY_TARGET, final_design
    from casmbs.errors import InputError
    from casmbs.optim.mma import mma

    mod = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
    over = dict(mod.SMALL) if args.small else {}
    over.update(nx=args.nx, ny=args.ny, r_min=args.r_min, density_map="outside", x_start=args.x_start)
    over.update({k: v for k, v in (("x_min", args.x_min), ("E_min", args.e_min)) if v is not None})
    options = {"move": args.move}
    for item in args.mma_option:
        name, _, val = item.partition("=")
        options[name] = _number(val)
    try:
        cont = Continuation(args.beta0, args.beta_max, 2.0, args.every, args.final_iter).validate()
        t0 = time.perf_counter()
        problem = mod.build(**over)
        t_build = time.perf_counter() - t0
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    records, cpu0 = [], cpu_s()

    def keep(rec):
        """Every record, with the CPU time so far, to ``--out/progress.json`` as it comes (a run stopped early
        keeps its history)."""
        records.append({**rec, "cpu_s": cpu_s() - cpu0, "rss_mb": rss_mb()})
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "progress.json").write_text(json.dumps(records, indent=1, default=float))

    def progress(rec):
        keep(rec)
        print(f"stage {rec['stage']} beta {rec['beta']:5g} it {rec['iteration']:4d}  mass {rec['mass']:.5f} kg  "
              f"KS/limit {rec['ratio']:.4f}  grey {100 * rec['grey_share']:5.1f} %  sims {rec['simulations']}  "
              f"CPU {records[-1]['cpu_s']:.0f} s", flush=True)

    def cycle(rec):
        keep(rec)
        print(f"cycle {rec['cycle']} beta {rec['beta']:5g}  mass {rec['mass']:.5f} kg  dynamic max "
              f"{rec['dynamic_max_mm']:.4f} mm  "
              f"Eq. (19) {rec['eq19'] if rec['eq19'] is None else round(rec['eq19'], 5)}"
              f"  static: {rec.get('static_iterations', '-')} iterations -> "
              f"{rec.get('static_mass', float('nan')):.5f} kg"
              f"  grey {100 * rec['grey_share']:5.1f} %  dynamic sims {rec['simulations']}"
              f"  CPU {records[-1]['cpu_s']:.0f} s  RSS {records[-1]['rss_mb']:.0f} MB",
              flush=True)

    try:
        if args.route == "eqsl":
            from casmbs.design.topology_eqsl import eqsl_topology
            res = eqsl_topology(problem, "eq22", mma, continuation=cont, ks_rho=args.ks_rho, options=options,
                                max_cycles=args.max_cycles, static_iter=args.static_iter, on_cycle=cycle,
                                cycle_move=args.cycle_move, kkt=not args.no_kkt)
            res.update(iterations=res["static_iterations"], gradients=res["dynamic_gradients"], stages=res["cycles"],
                       history=[], betas=cont.betas(), grey_band=[0.1, 0.9], ks_rho=args.ks_rho)
            print(f"KKT of the dynamic problem at the EQSL design: {res['kkt']}; status {res['status']}; "
                  f"lightest feasible cycle design: {res['best_feasible_cycle']}")
        else:
            res = optimize_topology(problem, "eq22", mma, continuation=cont, ks_rho=args.ks_rho,
                                    constraint=args.constraint, options=options, on_iterate=progress,
                                    scale_move=not args.no_scale_move)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res["cpu_s"] = cpu_s() - cpu0
    # the end design: thresholded if grey (--final), re-simulated carefully; on the run's simulator (cached)
    c_final = cpu_s()
    search = args.final_search or ("screened" if args.route == "eqsl" else "bisect")
    fin_nlp, screen, esl_sims = TopologyNLP(problem, "eq22", args.ks_rho), res.pop("screen", None), 0
    if search == "screened" and screen is None and res.get("status") == "resimulation_failed":
        print("the result did not re-simulate: no ESLs to screen with; the end design's levels by bisection")
        search = "bisect"
    try:
        if search == "screened" and screen is None and (args.final == "on" or (
                args.final == "auto" and res["grey_share"] > GREY_TARGET)):
            from casmbs.design.topology_eqsl import esl_screen     # the ESLs of the result: one more simulation
            screen, esl_sims = esl_screen(problem, "eq22", fin_nlp.ev.sim, res["x_phys"]), 1
        fin = final_design(fin_nlp, res["x_phys"], mode=args.final, careful=not args.no_careful, search=search,
                           screen=screen)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"error: the simulation of the result for its ESLs failed: {exc}", file=sys.stderr)
        return 1
    fin["simulations"] += esl_sims
    fin["cpu_s"] = cpu_s() - c_final
    res["final"] = fin
    n = problem.design0.size
    print(f"\n{args.nx} x {args.ny} = {n} densities, betas {res['betas']}, MMA {options}, KS rho {args.ks_rho:g}")
    lighter = 100 * (res["mass"] / TUBE_LINK2_KG - 1)
    print(f"mass {res['mass']:.5f} kg (tube link 2: {TUBE_LINK2_KG} kg, {lighter:+.1f} %)"
          f", max Eq. (22) deviation {1e3 * res['max_measure']:.4f} mm (limit {1e3 * res['limit']:g} mm)")
    grads = (f"adjoint gradients {res['gradients']}" if args.route == "nested" else
             f"dynamic adjoint gradients {res['gradients']} (the KKT check's), static multi-load-case gradients "
             f"{res['static_gradients']}")
    print(f"iterations {res['iterations']}, simulations {res['simulations']}, {grads}, "
          f"grey share (0.1 < x_p < 0.9) {100 * res['grey_share']:.2f} %, status {res['status']}, "
          f"build {t_build:.0f} s, optimization {res['time_s']:.0f} s wall, {res['cpu_s']:.0f} s CPU")
    thr = fin["thresholded"]
    if thr:
        if thr.get("screened"):
            print("screened statically (the ESLs of the last simulation): " + ", ".join(
                f"{r['level']:g}: {1e3 * r['static_max_measure']:.4f} mm" for r in thr["screened"]))
        tried = ", ".join(f"{t['level']:g}: {1e3 * t['max_measure']:.4f} mm{' careful' if t.get('careful') else ''}"
                          for t in thr["tried"])
        print(f"thresholded at x_p >= {thr['level']:g} (a changed design; tried {tried}): {fin['mass']:.5f} kg, "
              f"grey {100 * fin['grey_share']:.2f} % (before {100 * fin['grey_share_before']:.2f} %), "
              f"max deviation {1e3 * fin['max_measure']:.4f} mm")
    car = fin["careful"]
    if car is not None:
        print(f"careful re-simulation of the end design: max deviation {1e3 * car['max_measure']:.4f} mm at "
              f"t = {car['t_max']:g} s{'' if car['failed'] is None else ' FAILED: ' + car['failed']}")
    print(f"dynamic simulations in all: {res['simulations'] + fin['simulations']} ({fin['simulations']} for the end "
          f"design), CPU {res['cpu_s'] + fin['cpu_s']:.0f} s")
    if args.out is not None:
        _write(args.out, problem, res, over, options, args, t_build)
    end = fin["max_measure"] if car is None or car["failed"] is not None else car["max_measure"]
    feasible = end <= res["limit"] * (1 + 1e-6) and (car is None or car["failed"] is None)
    return 0 if feasible and res["status"] != "Simulation_Failed" else 1


def _write(out: Path, problem, res: dict, over: dict, options: dict, args, t_build: float) -> None:
    from casmbs.report.density_plots import density_fields, plot_density_fields

    out.mkdir(parents=True, exist_ok=True)
    topo = {k: res[k] for k in ("grey_share", "grey_band", "betas", "stages", "ks_rho", "iterations", "simulations",
                                "gradients", "status", "time_s")}
    topo.update(route=args.route, kkt=res.get("kkt"), static_gradients=res.get("static_gradients"),
                best_feasible_cycle=res.get("best_feasible_cycle"),
                cpu_s=res["cpu_s"], failed=None if res.get("failed") is None else
                {k: v for k, v in res["failed"].items() if k != "x"})
    final = {k: v for k, v in res["final"].items() if k != "x_phys"}
    doc = {"problem": "robot_topology", "method": f"topology {args.route} (MMA, Heaviside continuation)",
           "overrides": over, "mma_options": options, "scale_move": not args.no_scale_move,
           "constraint": args.constraint, "route": args.route,
           "objective_kg": res["mass"], "max_measure_m": res["max_measure"],
           "limit_m": res["limit"], "tube_link2_kg": TUBE_LINK2_KG, "build_s": t_build, "topology": topo,
           "final": final,
           "history": res["history"]}
    (out / "result.json").write_text(json.dumps(doc, indent=1, default=float))
    extra = {} if res.get("failed") is None else {"x_failed": res["failed"]["x"]}
    np.savez(out / "density.npz", x=res["x"], x_phys=res["x_phys"], x_final=res["final"]["x_phys"], **extra)
    fields = density_fields(problem, res["x_phys"]) + density_fields(problem, res["final"]["x_phys"])
    fields[0]["body"] = f"optimizer's: {res['mass']:.4f} kg, grey {100 * res['grey_share']:.1f} % (0.1 < x_p < 0.9)"
    fields[1]["body"] = (f"end design{' (thresholded)' if final['thresholded'] else ''}: {final['mass']:.4f} kg, "
                         f"grey {100 * final['grey_share']:.1f} %, {1e3 * final['max_measure']:.4f} mm")
    plot_density_fields(out / "density.png", fields, f"robot link 2, {problem.design0.size} densities")


def _compare(runs, out: Path) -> int:
    """Both routes' layouts, read from their result files (nothing solved)."""
    from casmbs.design.problem import load_problem_module
    from casmbs.report.density_plots import density_fields, plot_density_fields

    mod = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
    fields = []
    for run in runs:
        doc = json.loads((run / "result.json").read_text())
        problem = mod.build(**doc["overrides"])
        saved = np.load(run / "density.npz")
        end = doc.get("final")
        field, = density_fields(problem, saved["x_final"] if "x_final" in saved else saved["x_phys"])
        topo = doc["topology"]
        mass, dev = (doc["objective_kg"], doc["max_measure_m"]) if end is None else (end["mass"], end["max_measure"])
        sims = topo["simulations"] + (0 if end is None else end.get("simulations", 0))
        field["body"] = (f"{topo.get('route', 'nested')}: {mass:.4f} kg, {1e3 * dev:.4f} mm, "
                         f"{sims} dyn. sims"
                         + ("" if end is None else f", grey {100 * end['grey_share']:.1f} %"
                            + (" (thresholded)" if end["thresholded"] else "")))
        fields.append(field)
        print(f"{run}: {field['body']}")
    out.mkdir(parents=True, exist_ok=True)
    plot_density_fields(out / "compare.png", fields, f"robot link 2 (tube of Table 1: {TUBE_LINK2_KG} kg)")
    print(f"wrote {out / 'compare.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
