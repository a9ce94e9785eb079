"""The FFR robot (problems/robot_ffr.py) against the nonlinear-FE robot (problems/robot_2dof.py), in one process.

    python scripts/bench_ffr.py [--small] [--modes 1,2,4,6,10] [--repeat 3] [--skip-timing]

1. Deviation histories: at the paper's Table 1 and Table 2 designs, the Eq. (22) (Table 1) or Eq. (23)
   (Table 2) measure of the FFR robot with k fixed-interface modes per link (the basis computed at that
   design) against the nonlinear-FE robot at the same mesh (n_sub = 1, the paper's 2 elements per link):
   the maxima and max_n |c_FFR(t_n) - c_FE(t_n)| / max_n c_FE, per k.
2. The fixed basis's error: the same designs with the basis of the start design (50 mm).
3. Timing: the simulation wall time and CPU time (``time.process_time``) of each (kernels compiled, the chord
   stepper, after a warm-up run), the medians of ``--repeat`` runs, and the ratios FFR / FE; then per design one line: the ratio at the fewest modes
   within 1 % of the nonlinear FE (the speed target: at most 0.5) and at 2, 4 and 10 modes.

4. ``--optimize FORM``: the nested method with the fixed basis (``ffr_basis=fixed``: exact forward sensitivities
   of that basis; the method's default follows the basis, part 8) on the FFR robot in a basis-update loop: solve, recompute the basis at the optimum, solve again from it, until the design
   moves less than 1e-4 relative (at that point the basis is the design's own; there the fixed-basis gradient
   differs from the basis-following one by 0.16 %, tests/test_ffr.py and the report); printed per round.

5. ``--spin-up``: the spin-up beam (problems/spin_up_beam.py, Simo & Vu-Quoc) as one FFR body against the
   nonlinear beams: the linear FFR has no geometric (centrifugal) stiffening, so above the first bending
   frequency of the beam (3.8 rad/s; the hub reaches 4 rad/s) its tip deflection grows without bound.

6. ``--gradients``: the forward sensitivities of the Eq. (22) values (SMALL, 0.1 s) with the fixed basis
   against central differences of the same model, and against central differences of the basis-following
   response (the basis recomputed at every perturbed design: the full reduction's derivative), with the
   basis at the design itself and at 50 mm.

   The row "following (Nelson)": the sensitivities with the basis following the design (Simulator.basis_jacobian
   from casmbs.fem.assembly.ffr_parameter_jacobian: static modes by linear solves, normal modes by Nelson's
   method) against the basis-following differences.

7. ``--eqsl-ffr FORM``: the KPA ESL (``--method eqsl-ffr``, basis recomputed each cycle) with its wall time and
   the step kernels' compiles (the basis numbers are kernel inputs, so one compile serves every cycle's basis).
   Measured on the shared 2-core machine, Eq. (22), ``python -m casmbs.cli solve problems/robot_ffr.py
   --formulation eq22 --method eqsl-ffr --out DIR`` (cold caches):

   | code | wall (s, /usr/bin/time) | method wall_time_s | mass (kg) | simulations |
   | --- | --- | --- | --- | --- |
   | 9f89ae4 (basis constants in the kernels: a compile per cycle) | 176.9 | 170.0 | 1.209382597322947 | 6 |
   | this branch (basis an input: one compile, then cache hits) | 88.0 | 72.4 | 1.2093825973222494 | 6 |

   (the designs agree to 4e-11 mm; the colleague's 1118 s was measured under a heavier load).

8. ``--gradient-cost``: the gradient through the reduction, the bases following the design (the nested method's
   default on FFR problems, ``ffr_basis=follow``), at ``--repeat`` new designs near the Table 1 EQSL design, in one
   process: per design the simulation, the basis recomputation (bases, system, simulator: compiled kernels from
   the cache), ``dbeta/dd`` (Nelson) and the gradient (the discrete adjoint of the KS aggregate,
   casmbs/design/adjoint_ffr.py, and the forward recursion of the instant-wise values), medians, and the ratios
   to the simulation; beside them the fixed basis's adjoint gradient; the same ratios in CPU time (the
   process's, ``time.process_time``: on a loaded machine less noisy than the wall time). The adjoint of the KS
   value does not form ``dbeta/dd``: its contracted form ``B^T w`` (casmbs/design/basis_adjoint.py) is in the
   gradient's time, and the dbeta/dd column is ~0 on that row.

   ``--gradient-vars 4,20,40``: the same KS adjoint gradient (the basis derivative included) at these numbers of
   design variables (robot_ffr's ``design_elements = n / 2`` per link, the Table 1 EQSL design element-wise),
   against one simulation of the same model, wall and CPU, medians of ``--repeat`` new designs, one process.
   The mesh grows with the variables (``n_sub`` 4 per design element) unless ``--gradient-mesh N`` holds it at
   N frame elements per link at every size (e.g. 40: n_sub 20, 4, 2 at 4, 20, 40 variables).
   ``--gradient-parts N``: that gradient's parts at N variables (the default mesh), CPU ms, medians of 7 calls at
   one design, against one simulation: the invariants ``kappa(d, beta)``, the seeds, the compiled sweep, the
   start's adjoint (its static solve included), the invariants' reverse product and the basis adjoint.

Prints a Markdown table per part. ``--small``: h = 2 ms, horizons 0.2 s (a quick look, not the figures).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DESIGNS = {   # paper Tables 1 and 2, mm (problems/robot_2dof.py REFERENCE)
    "T1 EQSL": ("eq22", [45.40, 32.76, 37.99, 26.83]),
    "T1 integrated": ("eq22", [45.44, 32.69, 38.08, 26.78]),
    "T2 EQSL": ("eq23", [47.88, 34.51, 42.11, 30.08]),
    "T2 integrated": ("eq23", [48.59, 34.82, 41.60, 29.02]),
}


def _history(problem, formulation, design_mm, repeat):
    from casmbs.design.responses import measure_history
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    form = problem.formulation(formulation)
    sim = Simulator(assemble(problem.model), problem.time_grid(form.t_end), problem.rho_inf, problem.start,
                    compile=True)
    d = np.asarray(design_mm) * 1e-3
    traj = sim.run(d)                                  # the warm-up run (the compile is in the constructor)
    walls, cpus = [], []
    for _ in range(repeat):
        c0 = time.process_time()
        walls.append(sim.run(d).stats["wall_time_s"])
        cpus.append(time.process_time() - c0)
    return (measure_history(problem, formulation, traj), (float(np.median(walls)), float(np.median(cpus))),
            traj.stats.get("stepper"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--modes", default="1,2,4,10")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--designs", default=",".join(DESIGNS))
    ap.add_argument("--optimize", default="", help="formulation for part 4 (e.g. eq22); empty: skip")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--skip-table", action="store_true")
    ap.add_argument("--spin-up", action="store_true")
    ap.add_argument("--gradients", action="store_true")
    ap.add_argument("--eqsl-ffr", default="", help="formulation for part 7 (e.g. eq22); empty: skip")
    ap.add_argument("--gradient-cost", action="store_true", help="part 8: the gradient through the reduction")
    ap.add_argument("--gradient-vars", default="", help="part 8 at these numbers of design variables (e.g. "
                    "4,20,40: design_elements = n / 2 per link), the KS adjoint only; empty: skip")
    ap.add_argument("--gradient-mesh", type=int, default=0, help="with --gradient-vars: frame elements per link "
                    "at every size (n_sub = mesh / design_elements); 0: n_sub 4 per design element")
    ap.add_argument("--gradient-parts", type=int, default=0, help="the KS adjoint gradient's parts at this "
                    "number of design variables (CPU ms); 0: skip")
    args = ap.parse_args(argv)
    from casmbs.design.problem import load_problem_module

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    fe = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    common = {"h": 2e-3, "eq22_t_end": 0.2, "eq23_t_end": 0.2, "output_dt": 0.02} if args.small else {}
    modes = [int(k) for k in args.modes.split(",")]
    if args.optimize:
        _optimize(ffr, common, args.optimize, args.rounds)
    if args.spin_up:
        _spin_up(args.small)
    if args.gradients:
        _gradients(ffr)
    if args.eqsl_ffr:
        _eqsl_ffr(ffr, common, args.eqsl_ffr)
    if args.gradient_cost:
        _gradient_cost(ffr, common, args.repeat)
    if args.gradient_vars:
        sizes = [int(n) for n in args.gradient_vars.split(",")]
        _gradient_vars(ffr, common, args.repeat, sizes, args.gradient_mesh)
    if args.gradient_parts:
        _gradient_parts(ffr, common, args.gradient_parts)
    if args.skip_table:
        return 0
    summary = []
    print(f"| design | formulation | model | max (mm) | max abs diff / FE max | sim wall (s, median of {args.repeat}) | "
          f"sim CPU (s, median) | stepper | FFR / FE time (wall) | FFR / FE time (CPU) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.designs.split(","):
        form, dmm = DESIGNS[name]
        c_fe, (t_fe, cpu_fe), st = _history(fe.build(**common, n_sub=1), form, dmm, args.repeat)
        print(f"| {name} | {form} | nonlinear FE, n_sub 1 ({3 * 2 * 3} dofs) | {c_fe.max() * 1e3:.5f} | - | "
              f"{t_fe:.4f} | {cpu_fe:.4f} | {st} | 1 | 1 |")
        ratios = {}
        for k, basis in [(k, tuple(dmm)) for k in modes] + [(modes[-1], ())]:
            p = ffr.build(**common, n_sub=4, modes=k, basis_mm=basis)
            c, (t, cpu), st = _history(p, form, dmm, args.repeat)
            label = f"FFR {k} modes/link{' (basis at 50 mm)' if not basis else ''}, n_sub {p.params['n_sub']} " \
                    f"({p.model.n_dof} dofs)"
            dev = np.abs(c - c_fe).max() / c_fe.max()
            if basis:
                ratios[k] = (t / t_fe, dev, cpu / cpu_fe)
            print(f"| {name} | {form} | {label} | {c.max() * 1e3:.5f} | "
                  f"{dev:.3%} | {t:.4f} | {cpu:.4f} | {st} | {t / t_fe:.2f} | {cpu / cpu_fe:.2f} |", flush=True)
        summary.append((name, ratios))
    print()
    print("| design | fewest modes within 1 % | FFR / FE time there (wall, CPU) | at 2 / 4 / 10 modes (wall) | "
          "at 2 / 4 / 10 modes (CPU) |")
    print("| --- | --- | --- | --- | --- |")
    for name, ratios in summary:
        within = [k for k in sorted(ratios) if ratios[k][1] <= 0.01]
        first = f"{within[0]} | {ratios[within[0]][0]:.2f}, {ratios[within[0]][2]:.2f}" if within else "none | -"
        rest = " / ".join(f"{ratios[k][0]:.2f}" if k in ratios else "-" for k in (2, 4, 10))
        rest_cpu = " / ".join(f"{ratios[k][2]:.2f}" if k in ratios else "-" for k in (2, 4, 10))
        print(f"| {name} | {first} | {rest} | {rest_cpu} |", flush=True)
    return 0


class _Hooks:
    def record(self, entry):
        pass

    def progress(self, message):
        pass


def _optimize(ffr, common, formulation, rounds):
    from casmbs.methods import get_method

    nested = get_method("nested")
    d = None
    print("| round | basis (mm) | mass (kg) | design (mm) | iterations | simulations | status |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for k in range(rounds):
        p = ffr.build(**common, **({"basis_mm": tuple(np.round(d * 1e3, 6))} if d is not None else {}))
        start = p.design0 if d is None else d
        res = nested(p, formulation, start, {"ffr_basis": "fixed"}, _Hooks())
        basis = "d0 = 50" if d is None else np.round(d * 1e3, 3).tolist()
        print(f"| {k} | {basis} | {res.mass_kg:.5f} | {np.round(res.design * 1e3, 3).tolist()} | {res.iterations} | "
              f"{res.dynamic_simulations} | {res.status} |", flush=True)
        if d is not None and np.max(np.abs(res.design - d) / d) < 1e-4:
            break
        d = np.asarray(res.design, float)


def _spin_up(small: bool):
    """v_tip(t) of the spin-up beam: nonlinear beams against one FFR body of the same elements."""
    import math
    from dataclasses import replace

    import casadi as ca

    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import output_histories, simulator_for
    from casmbs.fem.ffr import FFRBody
    from casmbs.fem.model import Beam, Model

    spin = load_problem_module(str(ROOT / "problems" / "spin_up_beam.py"))
    over = {"h": 0.02, "t_end": 20.0, "output_dt": 0.5} if small else {}
    pn = spin.build(**over)
    m_nl = pn.model
    model = Model(gravity=(0.0, 0.0))
    model.add_design_variable("d")
    names = list(m_nl.nodes)
    nodes = tuple((n, m_nl.nodes[n].x, m_nl.nodes[n].y, m_nl.nodes[n].theta) for n in names)
    elements = tuple(Beam(b.name, b.node1, b.node2, b.section, design="d") for b in m_nl.beams)
    d0 = float(pn.design0[0])
    model.add_ffr_body(FFRBody("beam", nodes, elements, (names[0],), 4, "craig-bampton", (), {"d": d0}))
    model.pin_ground(names[0], "hub")
    p = pn.params
    model.prescribe_rotation(names[0], lambda t: spin.hub_angle(t, p), "hub angle theta(t)")
    L = p["length"]

    def v_tip(q, t):
        x, y, _ = model.coordinates(q)(names[-1])
        th = spin.hub_angle(t, p)
        return -ca.sin(th) * x + ca.cos(th) * y

    pf = replace(pn, model=model, outputs={"v_tip": v_tip, "u_tip": lambda q, t: 0 * t},
                 formulations={"tip": replace(pn.formulations["tip"],
                                              measure=lambda q, t: ca.fabs(v_tip(q, t)))}, bodies=())
    hn = output_histories(pn, simulator_for(pn, "tip").run(pn.design0))
    from casmbs.dynamics.simulate import Simulator
    from casmbs.errors import StepConvergenceError
    from casmbs.fem.assembly import assemble

    t_all = pn.time_grid(pn.formulations["tip"].t_end)
    try:
        vf = np.asarray(output_histories(pf, simulator_for(pf, "tip").run(pf.design0))["v_tip"])
    except StepConvergenceError as exc:    # the divergence is the finding: show the history up to it
        print(f"FFR spin-up: no converged step at t = {exc.t:.2f} s (the deflection diverges)")
        grid = t_all[t_all < exc.t - 0.5]
        traj = Simulator(assemble(model), grid, pf.rho_inf, pf.start).run(pf.design0)
        vf = np.asarray(output_histories(pf, traj)["v_tip"])
    vn = np.asarray(hn["v_tip"])
    print("| t (s) | v_tip nonlinear beams (m) | v_tip FFR, 4 modes (m) |")
    print("| --- | --- | --- |")
    t = t_all
    step = max(1, len(t) // 20)
    for k in range(0, len(t), step):
        print(f"| {t[k]:.2f} | {vn[k]:.5f} | {'-' if vf is None or k >= len(vf) else f'{vf[k]:.5f}'} |")
    omega1 = 3.516 * math.sqrt(p["EI"] / (p["rhoA"] * L**4))
    print(f"first bending frequency of the clamped beam 3.516 sqrt(EI/(rhoA L^4)) = {omega1:.3f} rad/s, "
          f"hub speed {p['omega_s']} rad/s")


def _gradients(ffr):
    from casmbs.design.sensitivities import evaluator

    over = {**ffr.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1}
    d = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3

    def values(x, basis_mm):
        return evaluator(ffr.build(**over, basis_mm=basis_mm), "eq22").values_and_jacobian(x, "forward")

    def central(f, x, h):
        return np.column_stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(x.size)])

    follow = central(lambda x: values(x, tuple(x * 1e3))[0], d, 1e-5)
    print("| basis | max abs(J - J_ref) / max abs(J_ref), J_ref = FD of the same fixed basis | "
          "same, J_ref = FD of the basis-following response | values vs the basis at the design |")
    print("| --- | --- | --- | --- |")
    c_d, _ = values(d, tuple(d * 1e3))
    for label, basis in (("at the design", tuple(d * 1e3)), ("at 50 mm", ())):
        c, J = values(d, basis)
        fixed = central(lambda x: values(x, basis)[0], d, 1e-6)
        print(f"| {label} | {np.abs(J - fixed).max() / np.abs(fixed).max():.2e} | "
              f"{np.abs(J - follow).max() / np.abs(follow).max():.2e} | {np.abs(c - c_d).max() / np.abs(c_d).max():.2e} |",
              flush=True)
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.design.responses import simulator_for
    from casmbs.fem.assembly import ffr_parameter_jacobian
    p = ffr.build(**over, basis_mm=tuple(d * 1e3))
    sim = simulator_for(p, "eq22")
    sim.basis_jacobian = ffr_parameter_jacobian(p.model, d)
    c, J = ConstraintSensitivities(p, "eq22", sim).values_and_jacobian(d, "forward")
    print(f"| following (Nelson) | - | {np.abs(J - follow).max() / np.abs(follow).max():.2e} | "
          f"{np.abs(c - c_d).max() / np.abs(c_d).max():.2e} |", flush=True)


def _eqsl_ffr(ffr, common, formulation):
    from casmbs.dynamics import simulate
    from casmbs.methods import get_method

    infos = []
    original = simulate.Simulator._compile_kernels

    def counting(self, option):
        info = original(self, option)
        infos.append(info)
        return info

    simulate.Simulator._compile_kernels = counting
    try:
        p = ffr.build(**common)
        t0 = time.perf_counter()
        res = get_method("eqsl-ffr")(p, formulation, p.design0, {}, _Hooks())
        wall = time.perf_counter() - t0
    finally:
        simulate.Simulator._compile_kernels = original
    hits = sum(bool(i.cache_hit) for i in infos)
    print("| formulation | mass (kg) | design (mm) | simulations | wall (s) | simulators | kernel cache hits | compile s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    print(f"| {formulation} | {res.mass_kg:.6f} | {np.round(res.design * 1e3, 3).tolist()} | {res.dynamic_simulations} | "
          f"{wall:.1f} | {len(infos)} | {hits} | {sum(i.time_s for i in infos):.1f} |", flush=True)


def _perturbed(d0: np.ndarray, k: int) -> np.ndarray:
    """The ``k``-th new design near ``d0`` (m): +-0.2 (k + 1) % and +-0.1 (k + 1) % in turn."""
    return d0 * (1 + 2e-3 * (k + 1) * np.resize([1.0, -1.0, 0.5, -0.5], d0.size))


def _timed_gradients(ev, d0, mode, repeat) -> dict:
    """Medians over ``repeat`` new designs of: the simulation (wall, CPU; the median of 3 runs each), the basis
    recomputation, ``dbeta/dd`` (the forward mode only) and the gradient (wall, CPU), in s."""
    rows = {k: [] for k in ("sim", "basis", "B", "grad", "sim_cpu", "B_cpu", "grad_cpu")}
    for k in range(repeat):
        d = _perturbed(d0, k)
        t0 = time.perf_counter()
        ev.values(d)
        stage = time.perf_counter() - t0
        before = dict(ev.times)
        B0, c0 = time.perf_counter(), time.process_time()
        if mode == "forward":       # the adjoint of one value contracts the basis derivative in its gradient
            ev.basis_jacobian(d)
        rows["B"].append(time.perf_counter() - B0)
        rows["B_cpu"].append(time.process_time() - c0)
        c0 = time.process_time()
        ev.jacobian(d, mode)
        rows["grad_cpu"].append(time.process_time() - c0)
        rows["grad"].append(ev.times["sensitivity_s"] - before["sensitivity_s"])
        sim = ev._stages[d.tobytes()].ev.sim
        walls, cpus = [], []
        for _ in range(3):
            c0 = time.process_time()
            walls.append(sim.run(d).stats["wall_time_s"])
            cpus.append(time.process_time() - c0)
        rows["sim"].append(float(np.median(walls)))
        rows["sim_cpu"].append(float(np.median(cpus)))
        rows["basis"].append(stage - rows["sim"][-1])
    return {k: float(np.median(v)) for k, v in rows.items()}


def _gradient_cost(ffr, common, repeat):
    """Part 8 (module docstring): medians over ``repeat`` designs, each met for the first time."""
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.basis_following import FollowingBasis
    from casmbs.design.sensitivities import ConstraintSensitivities

    d0 = np.array(DESIGNS["T1 EQSL"][1]) * 1e-3
    print("| constraint, gradient | values | simulation (s) | basis recomputation (s) | dbeta/dd (s) | gradient (s) | "
          "gradient / simulation | (dbeta/dd + gradient) / simulation | fixed basis's gradient / simulation | "
          "first build (s) | CPU: simulation (s) | CPU: gradient / simulation | CPU: (dbeta/dd + gradient) / simulation |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for label, agg, mode in (("Eq. (22) KS, discrete adjoint", Aggregation("ks", None), "discrete_adjoint"),
                             ("Eq. (22) instants, forward", None, "forward")):
        p = ffr.build(**common)
        ev = FollowingBasis(p, "eq22", agg)
        t0 = time.perf_counter()
        ev.values_and_jacobian(d0, mode)                 # builds (and compiles) what is built once
        first = time.perf_counter() - t0
        med = _timed_gradients(ev, d0, mode, repeat)
        p.model.set_ffr_basis(d0)
        fixed = ConstraintSensitivities(p, "eq22", None, agg)
        fixed.values_and_jacobian(d0, "discrete_adjoint" if agg is not None else "forward")
        t0 = time.perf_counter()
        for _ in range(repeat):
            fixed.jacobian(d0, "discrete_adjoint" if agg is not None else "forward")
        t_fixed = (time.perf_counter() - t0) / repeat
        print(f"| {label} | {ev.n_instants} | {med['sim']:.4f} | {med['basis']:.3f} | {med['B']:.3f} | "
              f"{med['grad']:.3f} | {med['grad'] / med['sim']:.1f} | {(med['B'] + med['grad']) / med['sim']:.1f} | "
              f"{t_fixed / med['sim']:.1f} | {first:.1f} | {med['sim_cpu']:.4f} | {med['grad_cpu'] / med['sim_cpu']:.1f} | "
              f"{(med['B_cpu'] + med['grad_cpu']) / med['sim_cpu']:.1f} |", flush=True)


def element_wise(d4_mm, per_link: int) -> np.ndarray:
    """The paper's 4 diameters (mm) as ``per_link`` design elements per link (m): each design element takes the
    diameter of the paper's element that holds its centre (robot_ffr's ``design_elements``)."""
    centre = (np.arange(per_link) + 0.5) / per_link            # along the link, 0..1
    half = (centre >= 0.5).astype(int)
    d4 = np.asarray(d4_mm, float) * 1e-3
    return np.concatenate([d4[half], d4[2 + half]])


def _gradient_vars(ffr, common, repeat, sizes, mesh):
    """Part 8 at ``sizes`` design variables (``design_elements = n_d / 2`` per link): the KS discrete adjoint's
    gradient through the reduction (the contracted basis derivative included) against one simulation, at the
    paper's Table 1 EQSL design made element-wise (:func:`element_wise`), ``repeat`` new designs near it.
    ``mesh``: frame elements per link, the same at every size (``n_sub = mesh / design_elements``); 0: the
    problem's ``n_sub`` per design element (the mesh grows with the variables)."""
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.basis_following import FollowingBasis

    print("| design variables | frame elements per link | dofs (reduced) | simulation (s) | gradient (s) | "
          "gradient / simulation | CPU: simulation (s) | CPU: gradient (s) | CPU: gradient / simulation | "
          "first build (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n_d in sizes:
        if n_d % 2 or n_d < 2:
            raise SystemExit(f"--gradient-vars: {n_d} is not 2 design elements per link times an integer")
        per_link = n_d // 2
        over = dict(common, design_elements=per_link)
        if mesh:
            if mesh % per_link:
                raise SystemExit(f"--gradient-mesh {mesh}: not a multiple of {per_link} design elements per link")
            over["n_sub"] = mesh // per_link
        p = ffr.build(**over)
        ev = FollowingBasis(p, "eq22", Aggregation("ks", None))
        d0 = element_wise(DESIGNS["T1 EQSL"][1], per_link)
        t0 = time.perf_counter()
        ev.values_and_jacobian(d0, "discrete_adjoint")       # builds (and compiles) what is built once
        first = time.perf_counter() - t0
        med = _timed_gradients(ev, d0, "discrete_adjoint", repeat)
        n_el = per_link * p.params["n_sub"]
        print(f"| {n_d} | {n_el} | {p.model.n_dof} | {med['sim']:.4f} | {med['grad']:.4f} | "
              f"{med['grad'] / med['sim']:.2f} | {med['sim_cpu']:.4f} | {med['grad_cpu']:.4f} | "
              f"{med['grad_cpu'] / med['sim_cpu']:.2f} | {first:.1f} |", flush=True)



def _gradient_parts(ffr, common, n_d, calls=7):
    """``--gradient-parts``: the parts of :func:`casmbs.design.adjoint_ffr.following_gradient` at ``n_d``
    variables, CPU ms, medians of ``calls`` (module docstring)."""
    import casadi as ca

    from casmbs.design.aggregation import Aggregation
    from casmbs.design.basis_following import FollowingBasis

    p = ffr.build(**dict(common, design_elements=n_d // 2))
    ev = FollowingBasis(p, "eq22", Aggregation("ks", None))
    d = _perturbed(element_wise(DESIGNS["T1 EQSL"][1], n_d // 2), 0)
    ev.values_and_jacobian(d, "discrete_adjoint")          # builds (and compiles) what is built once
    st = ev._stages[d.tobytes()]
    pair, sim, X = ev._adjoint_function(st), st.ev.sim, ev.trajectory(d)
    s, nd, times = sim.system, len(d), {}

    def timed(name, fn):
        c0 = time.process_time()
        out = fn()
        times.setdefault(name, []).append(1e3 * (time.process_time() - c0))
        return out

    beta = np.asarray(s.basis_params, float).ravel()
    for _ in range(calls):
        kappa = timed("kappa(d, beta) and p as a DM",
                      lambda: ca.DM(np.concatenate([d, pair.kernel_params(d, beta)[0].ravel()])))
        f, G, f_p = timed("seeds", lambda: pair.adjoint.seeds(X, kappa))
        lam0, g, _ = timed("sweep (compiled)",
                           lambda: pair.adjoint.sweep(X, G, pair.adjoint.t1, pair.adjoint.h, kappa))
        z0 = np.concatenate([s.q_ref, np.zeros(s.n_con)])
        zs = timed("static start", lambda: np.asarray(sim.static_solver(z0, np.concatenate([[sim.t[0]], d]))).ravel())
        gbar = timed("start's adjoint", lambda: np.asarray(f_p + g[:, :1]) + np.asarray(
            pair.initial_adjoint(zs, X[:, 0], kappa, lam0[:, :1])))
        kb_w = timed("kappa's reverse product", lambda: pair.kappa_vjp(d, beta, gbar[nd:])[1])
        timed("basis adjoint B^T w", lambda: pair.basis.vjp(s.model, d, kb_w))
        timed("whole gradient (following_gradient)", lambda: ev.jacobian(d, "discrete_adjoint"))
        timed("one simulation", lambda: sim.run(d))
    print(f"| part ({n_d} variables) | CPU (ms) | / simulation |")
    print("| --- | --- | --- |")
    sim_ms = float(np.median(times["one simulation"]))
    for name, v in times.items():
        print(f"| {name} | {np.median(v):.2f} | {np.median(v) / sim_ms:.2f} |", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
