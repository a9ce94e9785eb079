"""Speed targets of issue 25 in one process: the 3-D beams on the element-kernel fast path.

Printed, each as a ratio of median run times in the same process (the compiled chord stepper,
``compile=True``; build and compile times apart):

* the planar robot's 3-D twin (problems/robot_2dof.py with ``hinge_a_drive=elbow_motor``,
  :func:`casmbs.fem.planar_twin.spatial_twin`) against the planar simulation (target <= 3x);
* the spatial robot (problems/spatial_robot.py) at n_sub = 2, 4, 8 against n_sub = 1
  (targets <= 2.5, 5, 10x);
* the spatial robot's nested-adjoint gradient (the eq22 Jacobian by the discrete adjoint) in
  simulations (target <= 10).

``--kernel`` picks the beam3d element kernel: ``residual`` (the default, ``beam3d_residual``: the force in
one reverse sweep, 5.4 k instructions, its step kernel 0.11 M) or ``forces`` (the sum of
``beam3d_forces``, 7.3 k and 0.15 M: the kernels before, :data:`casmbs.dynamics.step_kernels.ELEMENT_RESIDUAL`);
``--kernel both`` measures the two in one process (before / after). ``--path`` picks how the 3-D beams reach the step kernels: ``element`` (the default: the element
groups, one beam3d kernel mapped over the beams, :mod:`casmbs.dynamics.step_kernels`) or
``expanded`` (``System.expanded()``: every element in the model-level SX graph, the reference);
``--path both`` runs the twin and the gradient both ways in one process (the mesh line only on the
element path: the expanded graphs of 16 and 32 beams take too long to build). ``--vm`` runs the
kernels through the CasADi virtual machine (``compile=False``) instead of compiled C: the 3-D kernels'
simulation library (4.3-4.7 MB of C with the chord driver, one per n_sub) takes minutes to compile on a loaded
machine. ``--policy both`` runs the mesh line under the chord stepper's rules before and after
(:data:`POLICIES`: the refresh lookahead, the reordering threshold), interleaved on the same libraries.

    python scripts/bench_spatial.py                       # t_end 0.2 s, element path, compiled
    python scripts/bench_spatial.py --t-end 0.5 --repeat 5 --kernel both --only twin
    python scripts/bench_spatial.py --only twin --vm      # twin, mesh or gradient
    python scripts/bench_spatial.py --only mesh --n-sub 8 # n_sub 1 and 8 only
    python scripts/bench_spatial.py --only mesh --policy both   # the chord stepper's rules before / after
    python scripts/bench_spatial.py --analyse             # counts, bandwidths, C sizes; nothing run
    python scripts/bench_spatial.py --only twin --profile # where a run's CPU goes: planar robot and twin
    python scripts/bench_spatial.py --only twin --predictor 2,4   # the chord predictor's degree, interleaved
    python scripts/bench_spatial.py --only kernels        # CPU per beam of beam3d's compiled element kernels

``--profile`` (with ``--only twin`` or ``--only mesh``) compiles the chord stepper with ``-DCASMBS_PROFILE``
(into ``$CASMBS_CACHE/profile``) and prints, per simulation, the CPU of the Jacobian refreshes, the residual
evaluations, the LU factorizations, the solves and the rest of the C loop (its timers cost about 1 us per
call: compare the parts, not the totals, with the runs above), and the initial state's CPU (the static
equilibrium and the consistent accelerations: as the chord stepper's runs take it, by the compiled kernels,
``Simulator._chord_initial_state``, and in brackets the CasADi VM's ``initial_state``), medians of ``--repeat`` runs.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from casmbs.design.problem import load_problem_module  # noqa: E402
from casmbs.dynamics import chord_stepper, step_kernels  # noqa: E402
from casmbs.dynamics.simulate import Simulator, uniform_grid  # noqa: E402
from casmbs.fem.assembly import assemble  # noqa: E402
from casmbs.fem.assembly3d import assemble3d  # noqa: E402
from casmbs.fem.planar_twin import spatial_twin  # noqa: E402

TWIN_TARGET = 3.0
MESH_TARGETS = {2: 2.5, 4: 5.0, 8: 10.0}
GRADIENT_TARGET = 10.0


def median_run(sim, design, repeat: int) -> tuple:
    """(median wall s, median CPU s, trajectory) of ``repeat`` runs after one untimed run."""
    sim.run(design)
    wall, cpu, traj = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        traj = sim.run(design)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    if traj.stats["path"] != "fast":
        raise SystemExit(f"not on the fast path: {traj.stats}")
    return statistics.median(wall), statistics.median(cpu), traj


OPTIONS = {"compile": True, "path": "element"}


def prepared(system):
    """``system`` on the chosen path (``OPTIONS["path"]``)."""
    return system.expanded() if OPTIONS["path"] == "expanded" else system


def simulator(system, pb, grid):
    comp = OPTIONS["compile"]
    sim = Simulator(prepared(system), grid, rho_inf=pb.rho_inf, start=pb.start, compile=comp,
                    stepper="chord" if comp else "newton")
    if comp and not sim.compiled:
        raise SystemExit(f"kernels not compiled: {sim.compile_info.message}")
    return sim


def line(label: str, sim, wall: float, cpu: float) -> str:
    return (f"  {label:<28} run {wall:8.4f} s (CPU {cpu:8.4f})  build {sim.build_time_s:6.1f} s  "
            f"compile {sim.compile_time_s:6.1f} s")


def twin_ratio(t_end: float, repeat: int, degrees=None) -> float:
    """The twin's CPU over the planar robot's (medians of ``repeat`` runs). ``degrees``: the chord stepper's
    predictor degrees (:data:`casmbs.dynamics.chord_stepper.PREDICTOR_DEGREE`, a runtime parameter of the same
    libraries) to compare, the runs of each interleaved round by round; None: the default only."""
    robot = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    pb = robot.build(hinge_a_drive="elbow_motor")
    grid = uniform_grid(pb.h, t_end)
    planar = simulator(assemble(pb.model), pb, grid)
    twin = simulator(assemble3d(spatial_twin(pb.model)), pb, grid)
    if degrees is None:
        wp, cp, tp = median_run(planar, pb.design0, repeat)
        print(line(f"planar robot ({len(grid) - 1} steps)", planar, wp, cp), flush=True)
        wt, ct, tt = median_run(twin, pb.design0, repeat)
        print(line("its 3-D twin", twin, wt, ct), flush=True)
        gap = max(np.abs(tp.dof(f"{n}.{c}") - tt.dof(f"{n}.{c}")).max() for n in pb.model.nodes for c in "xy")
        print(f"  twin - planar: max |dx|, |dy| {gap:.2e} m")
        print(f"  twin / planar: {wt / wp:.2f}x wall, {ct / cp:.2f}x CPU (target <= {TWIN_TARGET:g}x)")
        return ct / cp
    cpu = {(k, s): [] for k in degrees for s in ("planar", "twin")}
    counts = {}
    for sim in (planar, twin):
        sim.run(pb.design0)
    for _ in range(repeat):
        for k in degrees:
            for label, sim in (("planar", planar), ("twin", twin)):
                sim._chord._tol[7] = k
                c0 = time.process_time()
                traj = sim.run(pb.design0)
                cpu[k, label].append(time.process_time() - c0)
                counts[k, label] = traj.stats
    for sim in (planar, twin):
        sim._chord._tol[7] = chord_stepper.PREDICTOR_DEGREE
    for k in degrees:
        st = [counts[k, s] for s in ("planar", "twin")]
        cp, ct = (statistics.median(cpu[k, s]) for s in ("planar", "twin"))
        print(f"  predictor degree {k}: planar {cp * 1e3:.2f} ms CPU ({st[0]['jacobian_evaluations']} Jacobians, "
              f"{st[0]['residual_evaluations']} residuals), twin {ct * 1e3:.2f} ms ({st[1]['jacobian_evaluations']}, "
              f"{st[1]['residual_evaluations']}): twin / planar {ct / cp:.2f}x CPU (target <= {TWIN_TARGET:g}x)",
              flush=True)
    return ct / cp


#: the chord stepper's policies ``--policy`` compares: its module constants (runtime parameters of the same
#: compiled driver, so both run on the same libraries); "before": a refresh on every slow contraction and
#: the unknowns' own order below 200 unknowns, "after": the constants as they are
POLICIES = {"before": {"REFRESH_LOOKAHEAD": -1.0, "REORDER_MIN": 200}, "after": {}}


def policy_simulator(policy: str, system, pb, grid):
    """:func:`simulator` with the chord stepper built under ``policy`` (:data:`POLICIES`)."""
    saved = {k: getattr(chord_stepper, k) for k in POLICIES[policy]}
    try:
        for k, v in POLICIES[policy].items():
            setattr(chord_stepper, k, v)
        return simulator(system, pb, grid)
    finally:
        for k, v in saved.items():
            setattr(chord_stepper, k, v)


def mesh_ratios(t_end: float, repeat: int, n_subs=tuple(MESH_TARGETS), policies=("after",)) -> dict:
    """CPU times of the spatial robot at n_sub 1 and ``n_subs`` (a subset of :data:`MESH_TARGETS`) under each
    of ``policies`` (:data:`POLICIES`), the runs interleaved (round by round, every mesh and policy), and their
    ratios."""
    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    sims = {}
    for ns in (1, *n_subs):
        pb = mod.build(n_sub=ns, t_end=t_end)
        grid = uniform_grid(pb.h, t_end)
        system = assemble3d(pb.model)
        for pol in policies:
            sims[ns, pol] = policy_simulator(pol, system, pb, grid), pb
    wall, cpu, stats = {k: [] for k in sims}, {k: [] for k in sims}, {}
    for k, (sim, pb) in sims.items():
        sim.run(pb.design0)             # untimed
    for _ in range(repeat):
        for k, (sim, pb) in sims.items():
            t0, c0 = time.perf_counter(), time.process_time()
            traj = sim.run(pb.design0)
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
            if traj.stats["path"] != "fast":
                raise SystemExit(f"not on the fast path: {traj.stats}")
            stats[k] = traj.stats
    med = {k: statistics.median(v) for k, v in cpu.items()}
    for (ns, pol), (sim, pb) in sims.items():
        st = stats[ns, pol]
        label = f"spatial robot n_sub {ns}" + (f" {pol}" if len(policies) > 1 else "")
        print(line(f"{label} ({len(sim.t) - 1} steps)", sim, statistics.median(wall[ns, pol]), med[ns, pol])
              + f"  J {st['jacobian_evaluations']} R {st['residual_evaluations']} band {sim._chord.bandwidths}",
              flush=True)
    for pol in policies:
        for ns in n_subs:
            print(f"  {pol + ': ' if len(policies) > 1 else ''}n_sub {ns} / n_sub 1: {med[ns, pol] / med[1, pol]:.2f}x "
                  f"CPU (target <= {MESH_TARGETS[ns]:g}x)")
    return med


def gradient_cost(t_end: float, repeat: int) -> float:
    from casmbs.design import sensitivity_steps
    from casmbs.design.sensitivities import ConstraintSensitivities

    # the adjoint kernel compiled like the simulator's, whatever the horizon (by itself only from
    # COMPILE_MIN_STEPS steps, 500: at the default 200 steps the gradient ran in the CasADi VM)
    if OPTIONS["compile"]:
        sensitivity_steps.COMPILE_MIN_STEPS = 0

    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    pb = mod.build(t_end=t_end)
    sim = simulator(assemble3d(pb.model), pb, uniform_grid(pb.h, t_end))
    _, c_sim, _ = median_run(sim, pb.design0, repeat)
    ev = ConstraintSensitivities(pb, "eq22", sim=sim)
    d = np.asarray(pb.design0, dtype=float)
    ev.jacobian(d, "discrete_adjoint")                  # build (and first call) not timed
    cpu = []
    for _ in range(repeat):
        c0 = time.process_time()
        ev.jacobian(d, "discrete_adjoint")
        cpu.append(time.process_time() - c0)
    ratio = statistics.median(cpu) / c_sim
    print(f"  nested-adjoint eq22 Jacobian ({len(d)} variables, {ev.n_instants} values): {statistics.median(cpu):.3f} s CPU = "
          f"{ratio:.2f} simulations (target <= {GRADIENT_TARGET:g})")
    return ratio


def profile_run(label: str, system, pb, grid, repeat: int) -> None:
    """One line of where a simulation's CPU goes (``--profile``, module docstring): the C loop's parts by its
    ``-DCASMBS_PROFILE`` timers, the initial state apart; medians of ``repeat`` runs."""
    saved = {k: os.environ.get(k) for k in ("CASMBS_CACHE", "CASMBS_CFLAGS")}
    try:
        os.environ["CASMBS_CACHE"] = str(Path(saved["CASMBS_CACHE"] or Path.home() / ".cache" / "casmbs") / "profile")
        os.environ["CASMBS_CFLAGS"] = "-Og -DCASMBS_PROFILE"
        sim = Simulator(system, grid, rho_inf=pb.rho_inf, start=pb.start, compile=True)
    finally:
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    d = np.asarray(pb.design0, dtype=float)
    F, kd = sim.force_scale(d), sim.kernel_design(d)
    x0 = sim._chord_initial_state(d, F, kd)
    runs, init, init_vm = [], [], []
    for _ in range(repeat):
        c0 = time.process_time()
        sim._chord_initial_state(d, F, kd)
        c1 = time.process_time()
        _, status, st = sim._chord.run(x0, sim.t[1:], np.diff(sim.t), kd, F)
        c2 = time.process_time()
        sim.initial_state(d)
        runs.append((c2 - c1, st))
        init.append(c1 - c0)
        init_vm.append(time.process_time() - c2)
    runs.sort(key=lambda r: r[0])
    c, st = runs[len(runs) // 2]
    prof, nJ, nR, nit = st["profile_cpu_s"], st["jacobian_evaluations"], st["residual_evaluations"], st["newton_iterations"]
    us = lambda t, k: t / max(k, 1) * 1e6  # noqa: E731
    print(f"  {label}: {system.n_dof} + {system.n_con} unknowns, band {sim._chord.bandwidths}, {len(grid) - 1} steps; "
          f"C loop {c * 1e3:.1f} ms: Jacobian {nJ} x {us(prof['jacobian'], nJ):.0f} us = {prof['jacobian'] * 1e3:.1f} ms, "
          f"residual {nR} x {us(prof['residual'], nR):.2f} us = {prof['residual'] * 1e3:.1f} ms, "
          f"LU {nJ} x {us(prof['lu'], nJ):.1f} us, solves {nit} x {us(prof['solves'], nit):.2f} us = "
          f"{prof['solves'] * 1e3:.1f} ms, rest {(c - sum(prof.values())) * 1e3:.1f} ms; "
          f"initial state {statistics.median(init) * 1e3:.2f} ms "
          f"(in the CasADi VM {statistics.median(init_vm) * 1e3:.2f})", flush=True)


def profile(only: str, t_end: float, repeat: int, n_subs) -> None:
    """``--profile``: the planar robot and its twin (``only="twin"``) or the spatial robot per n_sub (``"mesh"``),
    with the element kernels' instruction counts."""
    from casmbs.fem import beam2d, beam3d

    for mod in (beam2d, beam3d):
        name = mod.__name__.rsplit(".", 1)[1]
        ek = step_kernels.element_kernels(name)
        print(f"  {name} kernels: residual {ek['r'].n_instructions()}, step (f_e, K_e) {ek['rj'].n_instructions()} "
              "instructions")
    if only == "twin":
        robot = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
        pb = robot.build(hinge_a_drive="elbow_motor")
        grid = uniform_grid(pb.h, t_end)
        profile_run("planar robot", prepared(assemble(pb.model)), pb, grid, repeat)
        profile_run("its 3-D twin", prepared(assemble3d(spatial_twin(pb.model))), pb, grid, repeat)
        return
    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    for ns in (1, *n_subs):
        pb = mod.build(n_sub=ns, t_end=t_end)
        profile_run(f"spatial robot n_sub {ns}", prepared(assemble3d(pb.model)), pb, uniform_grid(pb.h, t_end), repeat)


#: beams per call of ``--only kernels`` (one compiled function maps each element kernel over them)
KERNEL_BEAMS = 64


def kernel_times(repeat: int) -> dict:
    """``--only kernels``: CPU per beam [us] of beam3d's residual kernel ``beam3d_step_r`` and step kernel
    ``beam3d_step`` (f_e, K_e), each compiled (``$CASMBS_CFLAGS``, default -Og) mapped over :data:`KERNEL_BEAMS`
    beams at one state (a 0.3 m beam near its reference, random rates), medians of ``repeat`` x 10 calls."""
    import casadi as ca

    from casmbs import codegen
    from casmbs.fem import beam3d

    ek, N = step_kernels.element_kernels("beam3d"), KERNEL_BEAMS

    def mapped(name, f):
        ins = [ca.MX.sym(f"x{i}", f.size1_in(i), f.size2_in(i) * (N if i < 4 else 1)) for i in range(f.n_in())]
        outs = f.map(N)(*[ca.repmat(x, 1, N) if i >= 4 else x for i, x in enumerate(ins)])
        return ca.Function(name, ins, list(outs) if isinstance(outs, (list, tuple)) else [outs])

    res = codegen.compile_functions([mapped("beam3d_step_r_x64", ek["r"]), mapped("beam3d_step_x64", ek["rj"])])
    if not res.compiled:
        raise SystemExit(f"kernels not compiled: {res.message}")
    rng = np.random.default_rng(0)
    q = np.concatenate([[0, 0, 0], [1, 0, 0, 0], [0.3, 0, 0], [1, 0, 0, 0]]) + 1e-3 * rng.normal(size=14)
    props = np.array([7e7, 3e3, 4e3, 4e3, 1e-7, 1e-7, 2.5, 1e-3, 5e-4, 5e-4, 0.3])
    geometry = beam3d.reference_geometry([0, 0, 0], [0.3, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0])
    args = [np.tile(q[:, None], N), rng.normal(size=(14, N)), rng.normal(size=(14, N)), np.tile(props[:, None], N),
            geometry, [0.0, 0.0, -9.81]]
    out = {}
    for label, (name, extra) in {"residual": ("beam3d_step_r_x64", []), "step": ("beam3d_step_x64", [0.5, 1e6])}.items():
        f = res.functions[name]
        f(*args, *extra)
        cpu = []
        for _ in range(repeat):
            c0 = time.process_time()
            for _ in range(10):
                f(*args, *extra)
            cpu.append((time.process_time() - c0) / 10)
        out[label] = statistics.median(cpu) / N * 1e6
        print(f"  beam3d {label} kernel ({ek['r' if label == 'residual' else 'rj'].n_instructions()} instructions): "
              f"{out[label]:.2f} us CPU per beam", flush=True)
    return out


def _source_mb(functions) -> float:
    import casadi as ca

    cg = ca.CodeGenerator("size_probe", {"with_header": False})
    for f in functions:
        cg.add(f)
    return len(cg.dump()) / 1e6


def analyse(n_subs) -> None:
    """Where the time and the C go, from the kernels alone (no timing, nothing compiled): instructions
    per element kernel, the spatial robot's step Jacobian (size, bandwidth after reverse Cuthill-McKee,
    dense and band LU flops) per n_sub, and the C of its three step kernels."""
    import scipy.sparse as sps
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    from casmbs.dynamics import genalpha
    from casmbs.fem import beam2d, beam3d

    print("element kernels (instructions):")
    for mod in (beam2d, beam3d):
        fns = mod.functions()
        name = mod.__name__.rsplit(".", 1)[1]
        ek = step_kernels.element_kernels(name)
        print(f"  {name}: forces {fns['forces'].n_instructions()}, residual "
              f"{fns.get('residual', fns['forces']).n_instructions()}, step (f_e, K_e) {ek['rj'].n_instructions()}")
    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    p = genalpha.parameters(0.5)
    for ns in (1, *n_subs):
        s = assemble3d(mod.build(n_sub=ns).model)
        kernels = step_kernels.step_kernels(s, p)
        sp = kernels[1].sparsity_out(0)
        r, c = (np.asarray(a) for a in sp.get_triplet())
        N = sp.size1()
        A = sps.csr_matrix((np.ones(r.size), (r, c)), shape=(N, N))
        perm = reverse_cuthill_mckee(sps.csr_matrix(A + A.T), symmetric_mode=True)
        B = A[perm][:, perm].tocoo()
        bl, bu = int((B.row - B.col).max()), int((B.col - B.row).max())
        print(f"  spatial robot n_sub {ns}: {len(s.model.beams)} beams, step Jacobian {N} x {N}, RCM bandwidths "
              f"({bl}, {bu}); LU {2 / 3 * N**3 / 1e6:.2f} M flops dense, ~{2 * N * bl * (bl + bu) / 1e6:.2f} M banded")
        if ns == 1:
            G, Jz, jac = kernels
            print(f"  its C: ga_step_G {_source_mb([G]):.2f} MB, ga_step_G_jac_z {_source_mb([Jz]):.2f} MB, "
                  f"both {_source_mb([G, Jz]):.2f} MB, jac_ga_step_G {_source_mb([jac]):.2f} MB, "
                  f"all three {_source_mb(kernels):.2f} MB")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=0.2, help="horizon of every run, s (default 0.2)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--path", default="element", choices=("element", "expanded", "both"))
    ap.add_argument("--kernel", default="residual", choices=("residual", "forces", "both"))
    ap.add_argument("--vm", action="store_true", help="the CasADi VM (compile=False), the Newton stepper")
    ap.add_argument("--only", choices=("twin", "mesh", "gradient", "kernels"))
    ap.add_argument("--policy", default="after", choices=("before", "after", "both"),
                    help="the chord stepper's refresh rule and reordering threshold on the mesh line (POLICIES): "
                         "both = before and after, interleaved")
    ap.add_argument("--analyse", action="store_true",
                    help="instructions, the step Jacobian's bandwidth and LU flops per n_sub, the kernels' C; no runs")
    ap.add_argument("--profile", action="store_true",
                    help="with --only twin or mesh: the C loop's parts (-DCASMBS_PROFILE) and the initial state, per run")
    ap.add_argument("--predictor", default=None,
                    help="with --only twin: the chord stepper's predictor degrees to compare, comma-separated "
                         "(e.g. 2,4: the former quadratic and the default), interleaved on the same libraries")
    ap.add_argument("--n-sub", default=",".join(str(k) for k in MESH_TARGETS),
                    help="the mesh line's n_sub values beside 1, comma-separated (default 2,4,8; each is a compile)")
    a = ap.parse_args(argv)
    n_subs = tuple(int(x) for x in a.n_sub.split(","))
    unknown = [k for k in n_subs if k not in MESH_TARGETS]
    if unknown:
        ap.error(f"--n-sub: {unknown} not among the targets' n_sub {sorted(MESH_TARGETS)}")
    OPTIONS["compile"] = not a.vm
    if a.analyse:
        analyse(n_subs)
        return 0
    if a.only == "kernels":
        kernel_times(max(a.repeat, 3))
        return 0
    if a.profile:
        if a.only not in ("twin", "mesh") or a.vm:
            ap.error("--profile: with --only twin or --only mesh, compiled (not --vm)")
        profile(a.only, a.t_end, max(a.repeat, 3), n_subs)
        return 0
    paths = ("expanded", "element") if a.path == "both" else (a.path,)
    kernels = ("forces", "residual") if a.kernel == "both" else (a.kernel,)
    for path in paths:
        for kernel in kernels if path == "element" else ("forces",):
            OPTIONS["path"] = path
            step_kernels.ELEMENT_RESIDUAL = kernel == "residual"
            print(f"3-D beams: {path} path, {kernel if path == 'element' else 'forces'} kernel, "
                  f"{'VM (Newton stepper)' if a.vm else 'compiled (chord stepper)'}, t_end {a.t_end:g} s", flush=True)
            if a.only in (None, "twin"):
                twin_ratio(a.t_end, a.repeat, None if a.predictor is None
                           else tuple(int(x) for x in a.predictor.split(",")))
            if a.only in (None, "mesh") and (path == "element" or a.path == "expanded"):
                mesh_ratios(a.t_end, a.repeat, n_subs, ("before", "after") if a.policy == "both" else (a.policy,))
            if a.only in (None, "gradient"):
                gradient_cost(a.t_end, a.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
