"""The large shipped case (issue 26, item 5): build, one simulation, one aggregated gradient, memory.

problems/robot_2dof.py with ``design_elements`` N per link and ``wall_design`` (4 N design variables,
2 N n_sub beams), the formulation ``eq22_stress`` (Eq. 22 and every end section's stress, ``allowable``
25 MPa), aggregated by KS (rho 50) per member (``aggregate_over=member``: Eq. 22, link 1, link 2: three
values) at the Eq. (22) instants, optionally with the design filter. Per size, in a fresh process (so
that the peak memory is its own), the stages and their wall times:

* ``build``: the problem file's build() (solves nothing);
* ``assemble``: the model's System (SX functions);
* ``simulator``: the simulator's symbolic build, C generation and compilation (``compile``: auto, the
  simulator's rule; on; off), the C size and whether it compiled;
* ``sim``: one simulation of the start design (the second of two; the first is printed apart);
* ``gradient``: the aggregated constraint's discrete adjoint (:mod:`casmbs.design.adjoint`): its build
  (first call) and one call, in simulations;
* ``rss``: the process's peak resident memory after each stage (MB).

Times are CPU seconds of the measuring process (``time.process_time``: the C compiler runs in a child
process and is left out; its wall time is ``compile_s``), since on a shared machine wall times follow
the load.

A stage that exceeds ``--stage-timeout`` (s, whole process) is reported as not reached.

    PYTHONPATH=$PWD python scripts/bench_large_case.py [--sizes 25,50,100] [--filter-radius 0.05] \\
        [--compile auto|on|off] [--small] [--stage-timeout 3000]

Measured (2026-12-24, 2 cores shared by 8 engineers, load 13-20, CPU s of the process; ``--sizes 10,25,50``
and ``--sizes 50 --compile on``)::

    N/link   n_d beams  dofs |     assemble      simulator   C MB compiled |          sim |   grad build grad [sims]
        10    40    20    66 |     0.2 (  69)     0.8 ( 220)    0.0     True |     0.1 ( 220) |     1.0 ( 235)        2.42
        25   100    50   156 |     0.4 (  78)     1.6 ( 429)    3.3     True |     0.3 ( 429) |     2.6 ( 444)        2.10
        50   200   100   306 |     0.7 (  92)     4.5 ( 778)   10.7    False |    26.6 ( 778) |     5.8 ( 797)        0.05
        50   200   100   306 |     0.7 (  92)     4.5 ( 781)   10.7     True |     1.1 ( 781) |     5.4 ( 818)        1.41

(C MB 0.0: a cache hit.) That table is from before the kernels' design derivative went through the section properties
(casmbs/dynamics/step_kernels.py, ``props_partial``); the kernels' C then grew as about N^2 (3.3 MB at 25, 10.7 MB at 50
per link). Now the element kernels do not depend on n_design and the C grows with the mesh only (its sparsity
patterns): 10.8 MB at 500 per link, 2-3 minutes to compile (``--compile on``: it is above the 4 MB automatic limit).

Measured after (2026-12-24, load 20 on 2 cores, ``--sizes 500 --compile on``, library from the cache)::

    N/link   n_d beams  dofs |     assemble      simulator   C MB compiled |          sim
       500  2000  1000  3006 |     7.0 ( 343)    11.3 (1223)    0.0     True |     8.2 (6202)

The simulation there was the Newton stepper's graph: the chord stepper stopped at step 1 (its residual check,
1e-9 scaled, was below the round-off floor of 0.6 mm beams), and the fallback built the whole-run graph (5 GB).
With the check round-off aware (casmbs/dynamics/chord_stepper.py, ROUNDOFF_FACTOR) the chord stepper runs the
1320 steps in 6.6 s CPU at 1.32 GB (measured on the simulator directly; this script not re-run since).

Measured (2026-12-25, load 20 on 2 cores, ``--sizes 500 --compile on --checkpoint binomial --memory-mb 200``, after the
start's sensitivity from the element kernels, its transposed product and the ctypes sweep)::

    N/link   n_d beams  dofs |     assemble      simulator   C MB compiled |          sim |   grad build sweep/sim grad+sim
       500  2000  1000  3006 |     7.1 ( 321)    10.0 (1200)    0.0     True |     8.2 (2285) |    33.0 (2285)      2.60     2.60

(3 snapshots of units of 440 steps, recomputation 1.67, 171 MB kept; the checkpointed forward run 5.4 s, the gradient
4.0 of them; the process's peak 2.34 GB.)

``--sources`` measures only the kernels' generated C (not compiled), with and without ``--filter-radius``: at 500 per
link (2026-12-25, ``--sizes 500 --small --sources`` with and without ``--filter-radius 0.05``: the full grid's kernels,
another time step; ``W`` 159,112 nonzeros, applied outside the kernels) the step kernels 10.77 MB, the sweep's
``ga_adj_rho_y`` 2.62 MB and ``ga_adj_vjp`` 12.45 MB either way (with ``W`` inside the kernels, before, 54 and 49 MB).

``--design-per-element K`` (K > 1, a design mesh finer than the beams) measures the nested method's evaluation
(:class:`casmbs.methods.nested_model.SectionConstraint`): the section problem (the same beams, one variable per
section, no filter; at 500 per link the 2,000-variable case) simulated and differentiated at ``p = C d``, the
gradient chained once, ``J C``; ``--repeat`` runs (default 3) of the fine design's simulation and gradient,
alternated with the section problem's own at its start, in the same process on the same simulator. Measured
(2026-12-25, load 6.5-8.4 on 2 cores, ``--sizes 500 --design-per-element 10 --filter-radius 0.01 --compile on
--checkpoint binomial --memory-mb 200``): 20,000 variables, simulation 5.77, 7.44, 5.72 s, gradient 16.55, 17.11,
17.90 s (2.87, 2.30, 3.13 simulations); the 2,000 sections' own 5.75, 6.72, 6.30 s and 16.67, 16.73, 17.26 s
(2.90, 2.49, 2.74); peak 2.78 GB.

``--checkpoint binomial --snapshots 20`` (or ``--memory-mb M``) takes the gradient along a checkpointed
trajectory (:mod:`casmbs.design.checkpointed_adjoint`) and reports the recomputation ratio and the bytes kept;
``grad+sim`` is the gradient's cost with its simulation, in simulations.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

STAGES = ("build", "assemble", "simulator", "sim", "gradient_build", "gradient")


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def measure(n: int, args) -> dict:
    """One size in this process; prints one JSON line per stage as it finishes (a killed run keeps them)."""
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    def emit(stage, **kw):
        print(json.dumps({"stage": stage, "rss_mb": rss_mb(), **kw}), flush=True)

    mod = load_problem_module("problems/robot_2dof.py")
    kw = dict(mod.SMALL) if args.small else {}
    t0 = time.process_time()
    pb = mod.build(**kw, design_elements=n, wall_design=True, allowable=args.allowable,
                   filter_radius=args.filter_radius, design_per_element=args.design_per_element)
    if args.design_per_element > 1:
        return measure_sections(pb, time.process_time() - t0, args, emit)
    W = pb.model.design_map
    emit("build", s=time.process_time() - t0, n_design=len(pb.design0), beams=len(pb.model.beams),
         n_dof=pb.model.n_dof, filter_nnz=0 if W is None else int(W.nnz))
    t0 = time.process_time()
    system = assemble(pb.model)
    emit("assemble", s=time.process_time() - t0)
    form = pb.formulation(args.formulation)
    if args.sources:
        return measure_sources(pb, system, emit)
    compile_ = {"auto": None, "on": True, "off": False}[args.compile]
    t0 = time.process_time()
    sim = Simulator(system, pb.time_grid(form.t_end), pb.rho_inf, pb.start, compile=compile_)
    info = sim.compile_info
    emit("simulator", s=time.process_time() - t0, build_s=sim.build_time_s, compile_s=sim.compile_time_s,
         compiled=bool(sim.compiled), source_mb=(info.source_bytes or 0) / 1e6, message=info.message,
         steps=len(sim.t) - 1)
    d = pb.design0
    t0 = time.process_time()
    sim.packed(d)
    first = time.process_time() - t0
    t0 = time.process_time()
    sim.packed(d)
    t_sim = time.process_time() - t0
    emit("sim", s=t_sim, first_s=first)
    ev = ConstraintSensitivities(pb, args.formulation, sim, Aggregation("ks", 50.0, group=args.aggregate_over))
    if args.checkpoint != "off":
        return measure_checkpointed(ev, d, t_sim, args, emit)
    X = ev.trajectory(d)
    t0 = time.process_time()
    f = ev.function("discrete_adjoint")
    f(X, d)
    emit("gradient_build", s=time.process_time() - t0)
    t0 = time.process_time()
    c, J = f(X, d)
    t_grad = time.process_time() - t0
    J = np.asarray(J)
    # the simulation included: one gradient from a design = one simulation + the sweep
    emit("gradient", s=t_grad, simulations=t_grad / t_sim, with_simulation=1.0 + t_grad / t_sim,
         values=int(J.shape[0]), aggregates=np.asarray(c).ravel().tolist(), grad_norm=float(np.abs(J).max()))
    return {}


def measure_sections(pb, build_s: float, args, emit) -> dict:
    """A design mesh finer than the beams (``--design-per-element K > 1``) evaluated as the nested method does
    (:class:`casmbs.methods.nested_model.SectionConstraint`): the section problem (the same beams, one variable
    per section, no filter: the 2,000-variable case at 500 per link) simulated and differentiated at
    ``p = C d``, the gradient chained once, ``J C``. Its own simulation and gradient at its own start are
    measured in the same process, on the same simulator, beside the fine design's (``sim`` and ``gradient``
    are the fine design's, the map and its transpose included; ``sections_sim`` and ``sections_gradient`` the
    section problem's own)."""
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    t0 = time.process_time()
    space = pb.section_space()
    coarse = space.problem
    emit("build", s=build_s + time.process_time() - t0, n_design=len(pb.design0), beams=len(pb.model.beams),
         n_dof=pb.model.n_dof, filter_nnz=int(space.matrix.nnz), sections=len(coarse.design0))
    t0 = time.process_time()
    system = assemble(coarse.model)
    emit("assemble", s=time.process_time() - t0)
    form = coarse.formulation(args.formulation)
    compile_ = {"auto": None, "on": True, "off": False}[args.compile]
    t0 = time.process_time()
    sim = Simulator(system, coarse.time_grid(form.t_end), coarse.rho_inf, coarse.start, compile=compile_)
    info = sim.compile_info
    emit("simulator", s=time.process_time() - t0, build_s=sim.build_time_s, compile_s=sim.compile_time_s,
         compiled=bool(sim.compiled), source_mb=(info.source_bytes or 0) / 1e6, message=info.message,
         steps=len(sim.t) - 1)
    d, dc = pb.design0, coarse.design0
    ev = ConstraintSensitivities(coarse, args.formulation, sim, Aggregation("ks", 50.0, group=args.aggregate_over))
    sim.packed(dc)                                # the first run (loads the library) apart
    gradient = _section_gradient(ev, args)
    t_sim, t_sim_c, t_grad, t_grad_c = [], [], [], []
    for _ in range(args.repeat):                  # alternated, so that the load hits both alike
        t0 = time.process_time()
        sim.packed(space.sections(pb.check_design(d)))
        t_sim.append(time.process_time() - t0)
        t0 = time.process_time()
        sim.packed(coarse.check_design(dc))
        t_sim_c.append(time.process_time() - t0)
        t0 = time.process_time()
        c, Jp, summ = gradient(space.sections(pb.check_design(d)))
        J = space.pull_back(Jp)
        t_grad.append(time.process_time() - t0)
        t0 = time.process_time()
        cc, _, _ = gradient(coarse.check_design(dc))
        t_grad_c.append(time.process_time() - t0)
    emit("sections_sim", s=t_sim_c[-1], runs=t_sim_c)
    emit("sections_gradient", s=t_grad_c[-1], runs=t_grad_c, simulations=[g / s for g, s in zip(t_grad_c, t_sim_c)],
         aggregates=np.asarray(cc).ravel().tolist())
    emit("sim", s=t_sim[-1], runs=t_sim)
    ratios = [g / s for g, s in zip(t_grad, t_sim)]
    emit("gradient", s=t_grad[-1], runs=t_grad, simulations=ratios[-1], with_simulation=ratios[-1],
         ratios=ratios, values=int(J.shape[0]), n_design=int(J.shape[1]), aggregates=np.asarray(c).ravel().tolist(),
         grad_norm=float(np.abs(J).max()), **summ)
    return {}


def _section_gradient(ev, args):
    """``p -> (c, dc/dp, summary)``: the aggregated constraint's discrete adjoint along the stored trajectory
    (its simulation included), or along a checkpointed one (``--checkpoint``); built here, once."""
    if args.checkpoint == "off":
        f = ev.function("discrete_adjoint")

        def stored(p):
            X = ev.sim.packed(p)
            c, J = f(X, p)
            return c, np.asarray(J), {}
        stored(ev.problem.design0)
        return stored
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck

    opts = ck.CheckpointOptions(args.checkpoint, memory_mb=args.memory_mb, snapshots=args.snapshots)
    A = cka.CheckpointedAdjoint(ev.sim, cka.stepwise_functional(ev), opts)

    def checkpointed(p):
        fwd = A.forward(p)
        c, J = A.gradient(fwd)
        summ = A.summary(fwd)
        return c, np.asarray(J), {k: summ[k] for k in ("schedule", "snapshots", "unit_steps", "recomputation_ratio",
                                                       "stored_bytes_peak", "stored_path_bytes")}
    checkpointed(ev.problem.design0)
    return checkpointed


def measure_sources(pb, system, emit) -> dict:
    """Bytes of generated C (not compiled) of the simulator's step kernels (``ga_step_G``, ``ga_step_G_jac_z``,
    ``jac_ga_step_G``) and of the adjoint sweep's (``ga_adj_rho_y``, ``ga_adj_vjp`` of 8 seeds): the sizes the
    design filter must not change (casmbs/dynamics/step_kernels.py, ``outside_filter``)."""
    import casadi as ca
    from casmbs.design import adjoint_sweep
    from casmbs.dynamics import step_kernels
    from casmbs.dynamics.reduced import reduced_coordinates
    from casmbs.dynamics.simulate import Simulator

    def source_mb(functions) -> float:
        cg = ca.CodeGenerator("probe")
        for f in functions:
            cg.add(f)
        return len(cg.dump()) / 1e6

    t0 = time.process_time()
    sim = Simulator(system, pb.time_grid(0.01), pb.rho_inf, pb.start, compile=False)
    rc = reduced_coordinates(system)
    rho, _ = adjoint_sweep.rho_kernel(sim, rc)
    W = pb.model.design_map
    emit("sources", s=time.process_time() - t0, filter_nnz=0 if W is None else int(W.nnz),
         filter_outside=step_kernels.outside_filter(system) is not None,
         step_mb=source_mb(sim._kernels + [sim.step_jacobian]), rho_mb=source_mb([rho]),
         vjp_mb=source_mb([adjoint_sweep.vjp_kernel(sim, rc, 8)]))
    return {}


def measure_checkpointed(ev, d, t_sim: float, args, emit) -> dict:
    """The gradient along a checkpointed trajectory (:mod:`casmbs.design.checkpointed_adjoint`): its forward
    run (snapshots only) and backward sweep (units recomputed), the simulation included by construction."""
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck

    opts = ck.CheckpointOptions(args.checkpoint, memory_mb=args.memory_mb, snapshots=args.snapshots)
    t0 = time.process_time()
    A = cka.CheckpointedAdjoint(ev.sim, cka.stepwise_functional(ev), opts)
    fwd = A.forward(d)
    A.gradient(fwd)
    emit("gradient_build", s=time.process_time() - t0)
    t0 = time.process_time()
    fwd = A.forward(d)
    t_fwd = time.process_time() - t0
    c, J = A.gradient(fwd)
    t_grad = time.process_time() - t0
    summ = A.summary(fwd)
    emit("gradient", s=t_grad, simulations=t_grad / t_sim, with_simulation=t_grad / t_sim, forward_s=t_fwd,
         values=int(np.asarray(J).shape[0]), aggregates=np.asarray(c).ravel().tolist(),
         grad_norm=float(np.abs(np.asarray(J)).max()),
         **{k: summ[k] for k in ("schedule", "snapshots", "unit_steps", "recomputation_ratio", "stored_bytes_peak",
                                 "stored_path_bytes")})
    return {}


def run_size(n: int, args) -> dict:
    """The stages of one size from a child process (``--one N``), those it reached before the timeout."""
    cmd = [sys.executable, __file__, "--one", str(n), "--compile", args.compile, "--allowable", str(args.allowable),
           "--filter-radius", str(args.filter_radius), "--formulation", args.formulation,
           "--aggregate-over", args.aggregate_over, "--checkpoint", args.checkpoint,
           "--design-per-element", str(args.design_per_element), "--repeat", str(args.repeat)] + \
        (["--small"] if args.small else [])
    cmd += ["--sources"] if args.sources else []
    cmd += (["--memory-mb", str(args.memory_mb)] if args.memory_mb is not None else []) + \
        (["--snapshots", str(args.snapshots)] if args.snapshots is not None else [])
    out: dict = {}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    t0 = time.perf_counter()
    try:
        for line in proc.stdout:
            if line.startswith("{"):
                rec = json.loads(line)
                out[rec.pop("stage")] = rec
                print(f"  N={n}: {list(out)[-1]} {out[list(out)[-1]]}", file=sys.stderr, flush=True)
            if time.perf_counter() - t0 > args.stage_timeout:
                proc.kill()
                out["timeout"] = True
                break
        proc.wait(timeout=max(1.0, args.stage_timeout - (time.perf_counter() - t0)))
    except subprocess.TimeoutExpired:
        proc.kill()
        out["timeout"] = True
    out["returncode"] = proc.returncode
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="25,50,100", help="design elements per link")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--compile", default="auto", choices=("auto", "on", "off"))
    ap.add_argument("--allowable", type=float, default=25e6, help="Pa")
    ap.add_argument("--filter-radius", type=float, default=0.0, help="m")
    ap.add_argument("--design-per-element", type=int, default=1,
                    help="design elements per beam element (problems/robot_2dof.py design_per_element)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="with --design-per-element > 1: simulations and gradients measured (alternated with the "
                         "section problem's own)")
    ap.add_argument("--formulation", default="eq22_stress")
    ap.add_argument("--aggregate-over", default="member")
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--checkpoint", default="off", choices=("off", "uniform", "binomial"),
                    help="the gradient along a checkpointed trajectory (off: the stored one)")
    ap.add_argument("--memory-mb", type=float, default=None, help="checkpointing budget (MB)")
    ap.add_argument("--snapshots", type=int, default=None, help="checkpointing snapshots")
    ap.add_argument("--stage-timeout", type=float, default=3000.0, help="s, per size")
    ap.add_argument("--sources", action="store_true",
                    help="only the kernels' generated C (MB, not compiled), with the given --filter-radius")
    args = ap.parse_args()
    if args.one is not None:
        measure(args.one, args)
        return 0
    rows = {int(n): run_size(int(n), args) for n in args.sizes.split(",")}
    if args.sources:
        print(f"robot, wall_design, filter radius {args.filter_radius:g} m: generated C of the kernels [MB]")
        print(f"{'N/link':>6} {'n_d':>5} {'W nnz':>7} {'outside':>7} | {'step kernels':>12} {'ga_adj_rho_y':>12} "
              f"{'ga_adj_vjp':>10}")
        for n, r in rows.items():
            b, c = r.get("build", {}), r.get("sources")
            cells = (f"{c['filter_nnz']:7d} {str(c['filter_outside']):>7} | {c['step_mb']:12.2f} {c['rho_mb']:12.2f} "
                     f"{c['vjp_mb']:10.2f}") if c else "not reached"
            print(f"{n:6d} {b.get('n_design', 0):5d} {cells}")
        return 0
    print(f"robot {args.formulation}{' SMALL' if args.small else ''}, wall_design, KS(50) per "
          f"{args.aggregate_over}, filter radius {args.filter_radius:g} m, {args.design_per_element} design elements "
          f"per beam, compile {args.compile}: CPU s "
          f"(peak RSS MB)")
    print(f"{'N/link':>6} {'n_d':>5} {'beams':>5} {'dofs':>5} | {'assemble':>12} {'simulator':>14} {'C MB':>6} "
          f"{'compiled':>8} | {'sim':>12} | {'grad build':>12} {'sweep/sim':>9} {'grad+sim':>8}")
    for n, r in rows.items():
        def cell(stage, width=12):
            if stage not in r:
                return f"{'-':>{width}}"
            return f"{r[stage]['s']:7.1f} ({r[stage]['rss_mb']:4.0f})".rjust(width)
        b = r.get("build", {})
        sim = r.get("simulator", {})
        g = r.get("gradient")
        grad = f"{g['simulations']:9.2f} {g['with_simulation']:8.2f}" if g else f"{'-':>9} {'-':>8}"
        if g and "forward_s" in g:     # checkpointed: the schedule, and the gradient in forward runs
            grad += (f"  ({g['schedule']}, {g['snapshots']} snapshots of units of {g['unit_steps']} steps, "
                     f"recomputation {g['recomputation_ratio']:.2f}, kept {g['stored_bytes_peak'] / 1e6:.0f} MB; "
                     f"forward run {g['forward_s']:.1f} s, gradient = {g['s'] / g['forward_s']:.2f} forward runs)")
        print(f"{n:6d} {b.get('n_design', 0):5d} {b.get('beams', 0):5d} {b.get('n_dof', 0):5d} | "
              f"{cell('assemble')} {cell('simulator', 14)} {sim.get('source_mb', 0):6.1f} "
              f"{str(sim.get('compiled', '-')):>8} | {cell('sim')} | {cell('gradient_build')} {grad}"
              f"{'  (stopped: timeout)' if r.get('timeout') else ''}")
        if g and "ratios" in g:        # --design-per-element > 1: the runs, and the section problem's own
            sc, gc = r["sections_sim"], r["sections_gradient"]
            print(f"       {b['n_design']} variables through C ({b['filter_nnz']} nonzeros) on {b['sections']} "
                  f"sections: sim {', '.join(f'{t:.2f}' for t in r['sim']['runs'])} s, gradient "
                  f"{', '.join(f'{t:.2f}' for t in g['runs'])} s = {', '.join(f'{x:.2f}' for x in g['ratios'])} "
                  f"simulations; the {b['sections']}-variable problem's own: sim "
                  f"{', '.join(f'{t:.2f}' for t in sc['runs'])} s, gradient {', '.join(f'{t:.2f}' for t in gc['runs'])}"
                  f" s = {', '.join(f'{x:.2f}' for x in gc['simulations'])} simulations"
                  + (f"; {g['schedule']}, {g['snapshots']} snapshots of {g['unit_steps']} steps, recomputation "
                     f"{g['recomputation_ratio']:.2f}" if "schedule" in g else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
