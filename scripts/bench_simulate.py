"""Speed benchmark of issues 2 and 16: one robot simulation (1320 steps) by casmbs and by Exudyn.

Same robot, step h, horizon (eq22, 0.66 s) and rho_inf for all, in one process.
casmbs (the problem's mesh, n_sub = 1) runs three ways: through the CasADi virtual
machine (``compile=False``), with its step kernels compiled to C and the Newton
stepper (``stepper="newton"``: CasADi's rootfinder per step, ``mapaccum`` over the
steps; the old fast path, kept as the baseline) and with the compiled chord stepper
(``stepper="chord"``, the default: the whole run in one C function,
:mod:`casmbs.dynamics.chord_stepper`); the build (symbolic) and the compilation (or
cache load) are timed apart from the runs. Exudyn (optional, ``pip install exudyn``,
scripts/exudyn_robot.py) runs two models, its ANCF cable elements and its geometrically
exact planar beams, on a mesh-convergence line (2, 4, 8 elements per link, and 16 for
the beams); a mesh counts as converged when doubling it changes max eq22 by less than
``CONVERGED`` (1 %). Exudyn is timed on its dynamic solve only (its static equilibrium
is part of its build), while a casmbs run includes its static equilibrium.

Printed: build, compile (and whether it was a cache hit), the median run time (wall
and CPU) of each, the ratio casmbs / (fastest mesh-converged Exudyn model) (target
<= 0.15), the relative agreement of the maxima of Eq. (22) and Eq. (23) (target <= 3 %),
and the time of one forward sensitivity (4 directions) and one adjoint Jacobian of
the eq22 constraints, compiled and not.

    python scripts/bench_simulate.py                     # everything
    python scripts/bench_simulate.py --repeat 9 --no-sensitivities
    python scripts/bench_simulate.py --profile           # where a step's time goes (compiles a profiling library)
    python scripts/bench_simulate.py --flags-study       # compile/run time of -O0, -Og, -O1, -O2 (minutes)
    python scripts/bench_simulate.py --scaling-only      # only the tables against n_sub and the steps

Scaling tables (issue 16 item 6, ``--scaling``, on by default): the compiled run
time against the mesh (n_sub = 1, 2, 4, 8 at 1320 steps; limits 2.5x, 5x, 10x the
n_sub = 1 time) and against the number of steps (660, 1320, 2640 by h = 1e-3,
5e-4, 2.5e-4 s at n_sub = 1), each with its build and compile time; every size
must run compiled (the step kernels come from one element kernel mapped over
the beams, :mod:`casmbs.dynamics.step_kernels`), with the chord stepper (``--stepper``).
Wall and CPU (process) medians are printed: on a loaded machine the CPU time is the
steadier of the two.

The compile cache is ``$CASMBS_CACHE`` or ``~/.cache/casmbs``; ``--fresh-cache``
compiles into a new temporary folder (shows the compile time of a cache miss).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from casmbs.fem.assembly import assemble  # noqa: E402
from casmbs.design.problem import load_problem_module  # noqa: E402
from casmbs.design.responses import constraint_function, instant_indices, measure_history  # noqa: E402
from casmbs.dynamics.simulate import Simulator  # noqa: E402

DESIGN_MM = [45.40, 32.76, 37.99, 26.83]      # paper Table 1 (EQSL), eq22 at about 1 mm
TARGET_RATIO = 0.15
CONVERGED = 0.01                                     # largest change of max eq22 when the mesh doubles
EXUDYN_MESHES = {"ancf": (1, 2, 4), "ge2d": (1, 2, 4, 8)}   # n_sub: 2, 4, 8 (16) elements per link
TARGET_AGREEMENT = 0.03
MESH_LIMITS = {1: 1.0, 2: 2.5, 4: 5.0, 8: 10.0}      # n_sub -> largest run time / run time at n_sub = 1
STEP_SIZES = (1e-3, 5e-4, 2.5e-4)                    # s: 660, 1320, 2640 steps to 0.66 s


def median_time(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def median_wall_cpu(fn, repeat: int):
    """(median wall s, median CPU s, last result) of ``repeat`` calls."""
    wall, cpu, out = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), out


def maxima(problem, traj) -> dict:
    out = {}
    for name in ("eq22", "eq23"):
        form = problem.formulation(name)
        idx = instant_indices(traj.t, form.instants)
        out[name] = float(measure_history(problem, name, traj)[idx].max())
    return out


def casmbs_runs(problem, system, grid, design, repeat: int, compile_kernels: bool, stepper: str = "chord") -> dict:
    sim = Simulator(system, grid, problem.rho_inf, problem.start, compile=compile_kernels, stepper=stepper)
    sim.run(design)                                   # first call: memory set-up, not timed
    wall, cpu, traj = median_wall_cpu(lambda: sim.run(design), repeat)
    assert traj.stats["path"] == "fast", traj.stats
    return {"sim": sim, "traj": traj, "run_s": wall, "cpu_s": cpu, "build_s": sim.build_time_s,
            "compile_s": sim.compile_time_s, "info": sim.compile_info, "stepper": traj.stats["stepper"]}


def sensitivity_times(problem, sim, design, repeat: int) -> tuple:
    c = constraint_function(problem, "eq22", sim)
    fwd4 = c.forward(4)
    nc = c.size1_out(0)
    adj = c.reverse(nc)
    t_fwd, J = median_time(lambda: np.asarray(fwd4(design, 0, np.eye(4))), repeat)
    t_adj, Ja = median_time(lambda: np.asarray(adj(design, 0, np.eye(nc))).T, repeat)
    return t_fwd, t_adj, J, Ja


def exudyn_run(problem, design, t_end: float, repeat: int, element: str, n_sub: int) -> dict:
    from exudyn_robot import simulate_exudyn

    p = problem.params
    runs = [simulate_exudyn(design, n_sub=n_sub, h=p["h"], t_end=t_end, rho_inf=p["rho_inf"],
                            hold_after_T=p["hold_after_T"], element=element)
            for _ in range(repeat)]
    return {"run_s": statistics.median(r["wall_time_s"] for r in runs),
            "cpu_s": statistics.median(r["cpu_time_s"] for r in runs), "build_s": runs[-1]["build_time_s"],
            "eq22": float(runs[-1]["eq22"].max()), "eq23": float(runs[-1]["eq23"].max()),
            "coordinates": runs[-1]["n_coordinates"]}


def exudyn_models(problem, design, t_end: float, repeat: int):
    """{(element, n_sub): run} on the mesh-convergence lines, each flagged 'converged'; None without exudyn."""
    try:
        import exudyn  # noqa: F401
    except ImportError:
        return None
    out = {}
    for element, meshes in EXUDYN_MESHES.items():
        rows = [exudyn_run(problem, design, t_end, repeat, element, ns) for ns in meshes]
        for ns, r, finer in zip(meshes, rows, rows[1:] + [None]):
            r["change"] = None if finer is None else abs(finer["eq22"] - r["eq22"]) / r["eq22"]
            r["converged"] = r["change"] is not None and r["change"] < CONVERGED
            out[element, ns] = r
    return out


def print_exudyn(models, ours: dict, cc: dict) -> None:
    print(f"exudyn (dynamic solve; median; converged = max eq22 changes < {CONVERGED * 100:.0f} % when the mesh "
          f"doubles; ratio = casmbs chord / exudyn, wall and CPU):")
    print(f"  {'model':6s} {'el/link':>7s} {'coords':>6s} {'run s':>7s} {'cpu s':>7s} {'eq22 mm':>9s} {'eq23 mm':>9s} "
          f"{'vs casmbs':>9s} {'change':>7s} {'ratio':>6s} {'cpu ratio':>9s}")
    for (element, ns), r in models.items():
        change = "" if r["change"] is None else f"{r['change'] * 100:6.3f}%"
        agree = abs(ours["eq22"] - r["eq22"]) / r["eq22"]
        print(f"  {element:6s} {2 * ns:7d} {r['coordinates']:6d} {r['run_s']:7.4f} {r['cpu_s']:7.4f} "
              f"{r['eq22'] * 1e3:9.6f} {r['eq23'] * 1e3:9.6f} {agree * 100:8.3f}% {change:>7s} "
              f"{cc['run_s'] / r['run_s']:6.3f} {cc['cpu_s'] / r['cpu_s']:9.3f}" + ("  converged" if r["converged"] else ""))
    conv = {k: r for k, r in models.items() if r["converged"]}
    if not conv:
        print("  no Exudyn model is mesh-converged on these lines: ratio not judged")
        return
    key = min(conv, key=lambda k: conv[k]["cpu_s"])
    ex = conv[key]
    ratio, cpu_ratio = cc["run_s"] / ex["run_s"], cc["cpu_s"] / ex["cpu_s"]
    ok = cpu_ratio <= TARGET_RATIO
    agree = {k: abs(ours[k] - ex[k]) / ex[k] for k in ("eq22", "eq23")}
    print(f"fastest mesh-converged Exudyn model: {key[0]}, {2 * key[1]} elements per link, "
          f"{ex['run_s']:.4f} s (CPU {ex['cpu_s']:.4f} s)")
    print(f"ratio casmbs/exudyn: chord {ratio:.3f} wall, {cpu_ratio:.3f} CPU (target <= {TARGET_RATIO}: "
          f"{'met' if ok else 'NOT met'})")
    print(f"agreement       : eq22 {agree['eq22'] * 100:.4f} %, eq23 {agree['eq23'] * 100:.4f} % (target <= "
          f"{TARGET_AGREEMENT * 100:.0f} %: {'met' if max(agree.values()) <= TARGET_AGREEMENT else 'NOT met'})")


def profile(problem, system, grid, design, repeat: int) -> None:
    """Where a step's time goes: the Newton stepper's counts and the chord stepper's C-level timers."""
    steps = len(grid) - 1
    print("\nprofile (CPU time; the chord stepper recompiled with -DCASMBS_PROFILE into a temporary cache)")
    saved = {k: os.environ.get(k) for k in ("CASMBS_CACHE", "CASMBS_CFLAGS")}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["CASMBS_CACHE"], os.environ["CASMBS_CFLAGS"] = tmp, "-Og -DCASMBS_PROFILE"
        sim = Simulator(system, grid, problem.rho_inf, problem.start, compile=True)
        x0 = np.asarray(sim.initial_state(design)).ravel()
        best = None
        for _ in range(repeat):
            c0 = time.process_time()
            _, status, st = sim._chord.run(x0, sim.t[1:], np.diff(sim.t), sim.kernel_design(np.asarray(design, float)))
            c = time.process_time() - c0
            if best is None or c < best[0]:
                best = (c, st)
    for k, v in saved.items():
        os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    c, st = best
    prof = st["profile_cpu_s"]
    nJ, nR, nit = st["jacobian_evaluations"], st["residual_evaluations"], st["newton_iterations"]
    us = lambda t, k: t / max(k, 1) * 1e6  # noqa: E731
    t_init, _, _ = median_wall_cpu(lambda: sim.initial_state(design), repeat)
    print(f"  chord, C loop {c:.4f} s (min of {repeat}) for {steps} steps: "
          f"Jacobian {nJ} evaluations ({nJ / steps:.3f}/step) {prof['jacobian']:.4f} s ({us(prof['jacobian'], nJ):.2f} us each); "
          f"residual {nR} ({nR / steps:.2f}/step) {prof['residual']:.4f} s ({us(prof['residual'], nR):.2f} us); "
          f"LU {prof['lu']:.4f} s ({us(prof['lu'], nJ):.2f} us); solves {nit} ({nit / steps:.2f}/step) "
          f"{prof['solves']:.4f} s ({us(prof['solves'], nit):.2f} us); rest (update, timers) "
          f"{c - sum(prof.values()):.4f} s; largest iterations in a step {st['max_iterations_in_a_step']}")
    print(f"  initial state (static equilibrium and consistent accelerations, CasADi VM): {t_init:.5f} s wall")
    # the Newton stepper: iterations counted on the careful path (the same Newton, in Python)
    newton = Simulator(system, grid, problem.rho_inf, problem.start, compile=True, stepper="newton")
    calls = {"n": 0}
    res_jac = newton._res_jac

    def counted(*a):
        calls["n"] += 1
        return res_jac(*a)
    newton._res_jac = counted
    newton.run(design, careful=True)
    newton.run(design)
    _, cpu, _ = median_wall_cpu(lambda: newton.run(design), repeat)
    jac_each = prof["jacobian"] / max(nJ, 1)
    res_each = prof["residual"] / max(nR, 1)
    per_step = calls["n"] / steps
    print(f"  newton (fast_newton per step, mapaccum through the CasADi VM): run {cpu:.4f} s CPU; "
          f"{per_step:.2f} Jacobian+residual evaluations per step (counted on the careful path, same tests), "
          f"one guard residual per step")
    kernels = steps * (per_step * jac_each + res_each)
    print(f"    kernels at the chord profile's unit costs: {kernels:.4f} s ({kernels / cpu * 100:.0f} %), "
          f"the rest (rootfinder's QR solves, VM, predictor, update, Python): {cpu - kernels:.4f} s")


def _timed_runs(sim, design, repeat: int) -> tuple:
    """(median wall s, median CPU s) of ``repeat`` runs after one untimed run."""
    sim.run(design)
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        traj = sim.run(design)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        assert traj.stats["path"] == "fast" and traj.stats["stepper"] == sim.stepper, traj.stats
    return statistics.median(wall), statistics.median(cpu)


def _scaling_row(mod, design, repeat: int, stepper: str = "chord", **overrides) -> dict:
    problem = mod.build(**overrides)
    t0 = time.perf_counter()
    system = assemble(problem.model)
    assemble_s = time.perf_counter() - t0
    grid = problem.time_grid(problem.formulation("eq22").t_end)
    sim = Simulator(system, grid, problem.rho_inf, problem.start, compile=True, stepper=stepper)
    info = sim.compile_info
    if not info.compiled:
        raise SystemExit(f"scaling table: {overrides} did not compile ({info.message})")
    wall, cpu = _timed_runs(sim, design, repeat)
    return {"beams": len(problem.model.beams), "dofs": system.n_dof, "steps": len(grid) - 1,
            "build_s": assemble_s + sim.build_time_s, "compile_s": sim.compile_time_s, "hit": info.cache_hit,
            "source_mb": None if info.source_bytes is None else info.source_bytes / 1e6, "wall_s": wall, "cpu_s": cpu}


def _print_rows(label, rows: dict, ref_key, limits=None) -> None:
    ref = rows[ref_key]
    print(f"  {label:>8s} {'beams':>5s} {'dofs':>4s} {'steps':>5s} {'build s':>8s} {'compile s':>10s} {'C MB':>5s} "
          f"{'run s':>7s} {'cpu s':>7s} {'ratio':>6s} {'cpu ratio':>9s}" + ("  limit" if limits else ""))
    for key, r in rows.items():
        src = "hit" if r["hit"] else f"{r['source_mb']:.2f}"
        line = (f"  {key:>8} {r['beams']:5d} {r['dofs']:4d} {r['steps']:5d} {r['build_s']:8.2f} {r['compile_s']:10.2f} "
                f"{src:>5s} {r['wall_s']:7.4f} {r['cpu_s']:7.4f} {r['wall_s'] / ref['wall_s']:6.2f} "
                f"{r['cpu_s'] / ref['cpu_s']:9.2f}")
        if limits:
            ok = r["wall_s"] / ref["wall_s"] <= limits[key] and r["cpu_s"] / ref["cpu_s"] <= limits[key]
            line += f"  {limits[key]:4.1f} {'met' if ok else 'NOT met'}"
        print(line)


def scaling_tables(mod, design, repeat: int, stepper: str = "chord") -> None:
    """Compiled run time against n_sub (1, 2, 4, 8) and against the steps (660, 1320, 2640)."""
    print(f"\nscaling, stepper {stepper}, compiled at every size (median of {repeat}; build = assembly + symbolic build; "
          f"compile 'hit' = loaded from the cache; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print("time against the mesh (1320 steps; ratio to n_sub = 1):")
    _print_rows("n_sub", {ns: _scaling_row(mod, design, repeat, stepper, n_sub=ns) for ns in MESH_LIMITS}, 1,
                MESH_LIMITS)
    print("time against the number of steps (n_sub = 1; ratio to 1320 steps, linear: 0.5, 1, 2):")
    _print_rows("h", {h: _scaling_row(mod, design, repeat, stepper, h=h) for h in STEP_SIZES}, 5e-4)


def flags_study(problem, system, grid, design, repeat: int) -> None:
    print("\ncompiler flags (each compiled into a fresh cache; run = median of %d)" % repeat)
    print(f"  {'flags':8s} {'compile s':>10s} {'run s':>8s} {'cpu s':>8s}")
    saved = {k: os.environ.get(k) for k in ("CASMBS_CACHE", "CASMBS_CFLAGS")}
    for flags in ("-O0", "-Og", "-O1", "-O2"):
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["CASMBS_CACHE"], os.environ["CASMBS_CFLAGS"] = tmp, flags
            r = casmbs_runs(problem, system, grid, design, repeat, True)
        print(f"  {flags:8s} {r['compile_s']:10.1f} {r['run_s']:8.4f} {r['cpu_s']:8.4f}")
    for k, v in saved.items():
        os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs per variant (median), default 7")
    ap.add_argument("--design", default=",".join(f"{d:.2f}" for d in DESIGN_MM), help="diameters in mm")
    ap.add_argument("--no-sensitivities", action="store_true", help="skip the derivative timings")
    ap.add_argument("--fresh-cache", action="store_true", help="compile into a new temporary cache")
    ap.add_argument("--flags-study", action="store_true", help="compile and run with -O0/-Og/-O1/-O2")
    ap.add_argument("--no-scaling", action="store_true", help="skip the tables against n_sub and the steps")
    ap.add_argument("--scaling-only", action="store_true", help="only the tables against n_sub and the steps")
    ap.add_argument("--stepper", choices=("chord", "newton"), default="chord", help="stepper of the scaling tables")
    ap.add_argument("--profile", action="store_true", help="where a step's time goes (compiles a profiling library)")
    args = ap.parse_args(argv)

    design = np.array([float(v) for v in args.design.split(",")]) * 1e-3
    mod = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    problem = mod.build()
    t_end = problem.formulation("eq22").t_end
    t0 = time.perf_counter()
    system = assemble(problem.model)
    assemble_s = time.perf_counter() - t0
    grid = problem.time_grid(t_end)
    p = problem.params
    print(f"robot: n_sub = {p['n_sub']}, {system.n_dof} dofs, {system.n_con} constraints, h = {p['h']} s, "
          f"{len(grid) - 1} steps to {t_end} s, rho_inf = {p['rho_inf']}, design {args.design} mm")
    print(f"assembly {assemble_s:.3f} s")
    if args.fresh_cache:
        os.environ["CASMBS_CACHE"] = tempfile.mkdtemp(prefix="casmbs_bench_")
    if args.scaling_only:
        scaling_tables(mod, design, args.repeat, args.stepper)
        return 0

    vm = casmbs_runs(problem, system, grid, design, max(1, min(args.repeat, 3)), False, "newton")
    old = casmbs_runs(problem, system, grid, design, args.repeat, True, "newton")
    cc = casmbs_runs(problem, system, grid, design, args.repeat, True, "chord")
    print(f"casmbs VM       : build {vm['build_s']:.3f} s, run {vm['run_s']:.4f} s, CPU {vm['cpu_s']:.4f} s "
          f"(median of {min(args.repeat, 3)})")
    for label, r in (("newton (old)", old), ("chord (new)", cc)):
        info = r["info"]
        if not info.compiled:
            print(f"casmbs {label}: NOT compiled ({info.message}); run {r['run_s']:.4f} s")
            continue
        how = "cache hit" if info.cache_hit else f"compiled {info.source_bytes / 1e6:.2f} MB of C"
        print(f"casmbs {label:12s}: build {r['build_s']:.3f} s, compile {r['compile_s']:.2f} s ({how}, flags "
              f"{' '.join(info.flags)}), run {r['run_s']:.4f} s, CPU {r['cpu_s']:.4f} s (median of {args.repeat}; "
              f"stepper {r['stepper']})")
    st = cc["traj"].stats
    if st["stepper"] == "chord":
        print(f"chord stepper   : {st['jacobian_evaluations']} Jacobian and {st['residual_evaluations']} residual "
              f"evaluations, {st['newton_iterations']} iterations for {st['steps']} steps")
    print(f"speed-up        : chord / newton {old['run_s'] / cc['run_s']:.2f}x wall, {old['cpu_s'] / cc['cpu_s']:.2f}x "
          f"CPU; newton / VM {vm['cpu_s'] / old['cpu_s']:.1f}x CPU")
    for label, r in (("newton vs VM", old), ("chord vs VM", cc)):
        dq = np.abs(r["traj"].q - vm["traj"].q).max()
        dl = np.abs(r["traj"].lam - vm["traj"].lam).max() / np.abs(vm["traj"].lam).max()
        print(f"{label:16s}: max |q difference| {dq:.1e} m, max |lam difference| / max |lam| {dl:.1e}")
    ours = maxima(problem, cc["traj"])
    print(f"casmbs maxima   : eq22 {ours['eq22'] * 1e3:.6f} mm, eq23 {ours['eq23'] * 1e3:.6f} mm")

    models = exudyn_models(problem, design, t_end, max(1, min(args.repeat, 3)))
    if models is None:
        print("exudyn          : not installed (pip install exudyn); comparison skipped")
    else:
        print_exudyn(models, ours, cc)

    if not args.no_sensitivities:
        fv, av, Jv, Jav = sensitivity_times(problem, vm["sim"], design, 1)
        fc, ac, Jc, Jac = sensitivity_times(problem, old["sim"], design, 3)
        scale = np.abs(Jv).max()
        print(f"eq22 sensitivities (67 instants x 4 diameters): forward, 4 directions: VM {fv:.3f} s, "
              f"compiled {fc:.3f} s; adjoint, 67 seeds: VM {av:.3f} s, compiled {ac:.3f} s")
        print(f"                  max |compiled - VM| / max|J|: forward {np.abs(Jc - Jv).max() / scale:.1e}, "
              f"adjoint {np.abs(Jac - Jav).max() / scale:.1e}")
    if args.profile:
        profile(problem, system, grid, design, args.repeat)
    if not args.no_scaling:
        scaling_tables(mod, design, args.repeat, args.stepper)
    if args.flags_study:
        flags_study(problem, system, grid, design, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
