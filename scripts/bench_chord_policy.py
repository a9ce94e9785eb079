"""The chord stepper's refresh rules A/B in one process: the same compiled library, the rules as runtime parameters.

For each model one :class:`casmbs.dynamics.simulate.Simulator` is compiled (chord stepper), and beside its own
stepper (``chosen``: the lookahead of :func:`casmbs.dynamics.chord_stepper.refresh_lookahead`, from the
kernels' counted cost ratio) three more :class:`~casmbs.dynamics.chord_stepper.ChordStepper` are made on the
same library, under the rules of :data:`POLICIES`:

- ``before``: a refresh on every slow contraction, the unknowns' own order below 200 unknowns (the rule before
  the lookahead and the reordering from 16 unknowns; the reference of the ratios);
- ``lookahead``: the lookahead always (k = ``REFRESH_LOOKAHEAD``), reordered from ``REORDER_MIN`` (the rule of
  main before the cost ratio chose it);
- ``no lookahead``: no lookahead, reordered from ``REORDER_MIN``.

The runs (``Simulator.run``, static start included) alternate over the policies ``--rounds`` times; printed per
model: the counted cost ratio (Jacobian / residual instructions) and the chosen k, per policy the Jacobian and
residual evaluations of one run, the median CPU time and its ratio to ``before`` (below 1: faster), and the
largest state difference from ``before`` (the rules change the iterates, not the solution, beyond the
stepper's tolerance).

    python scripts/bench_chord_policy.py                       # planar robot (Eq. 22), four-bar, spatial robot
    python scripts/bench_chord_policy.py --only robot,four_bar --rounds 21
    python scripts/bench_chord_policy.py --only spatial --n-sub 4   # a finer spatial mesh (minutes to compile)
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from casmbs.design.problem import load_problem_module  # noqa: E402
from casmbs.dynamics import chord_stepper  # noqa: E402
from casmbs.dynamics.simulate import Simulator, uniform_grid  # noqa: E402
from casmbs.dynamics.newton_checks import NEWTON_MAX_ITER, NEWTON_STEPTOL, STEP_CHECK_TOL  # noqa: E402
from casmbs.fem.assembly import assemble  # noqa: E402
from casmbs.fem.assembly3d import assemble3d  # noqa: E402
from casmbs.fem.planar_twin import spatial_twin  # noqa: E402

#: policy: (lookahead k or None for the simulator's own choice, REORDER_MIN)
POLICIES = {"before": (-1.0, 200), "lookahead": (chord_stepper.REFRESH_LOOKAHEAD, chord_stepper.REORDER_MIN),
            "no lookahead": (-1.0, chord_stepper.REORDER_MIN), "chosen": (None, chord_stepper.REORDER_MIN)}


def _problem(name: str, n_sub: int):
    """(label, problem, system, time grid) of a model of ``--only``."""
    load = lambda f: load_problem_module(str(ROOT / "problems" / f))  # noqa: E731
    if name == "robot":
        pb = load("robot_2dof.py").build()
        return "planar robot, Eq. 22", pb, assemble(pb.model), pb.time_grid(pb.formulation("eq22").t_end)
    if name == "four_bar":
        pb = load("four_bar.py").build()
        return "four-bar", pb, assemble(pb.model), uniform_grid(pb.params["h"], pb.params["t_end"])
    if name == "spatial":
        pb = load("spatial_robot.py").build(n_sub=n_sub)
        return (f"spatial robot, n_sub {n_sub}", pb, assemble3d(pb.model),
                uniform_grid(pb.params["h"], pb.params["t_end"]))
    if name == "twin":
        pb = load("robot_2dof.py").build(hinge_a_drive="elbow_motor")
        return ("3-D twin of the planar robot", pb, assemble3d(spatial_twin(pb.model)),
                uniform_grid(pb.params["h"], pb.params["t_end"]))
    raise SystemExit(f"--only: unknown model {name!r} (known: robot, four_bar, spatial, twin)")


def _stepper(sim, lookahead, reorder_min: int):
    """A ChordStepper on ``sim``'s library under one policy (``lookahead`` None: the simulator's own)."""
    if lookahead is None:
        return sim._chord
    saved = chord_stepper.REORDER_MIN
    chord_stepper.REORDER_MIN = reorder_min
    try:
        s = sim.system
        return chord_stepper.ChordStepper(sim.compile_info.library, sim.params, s.n_dof, s.n_con, sim._nd_kernel,
                                          NEWTON_STEPTOL, STEP_CHECK_TOL, NEWTON_MAX_ITER, lookahead=lookahead)
    finally:
        chord_stepper.REORDER_MIN = saved


def compare(name: str, n_sub: int, rounds: int) -> dict:
    """{policy: (median CPU s, stats, max |q - q_before|)} of one model; printed as it goes."""
    label, pb, system, grid = _problem(name, n_sub)
    sim = Simulator(system, grid, pb.rho_inf, pb.start, compile=True, stepper="chord")
    if sim._chord is None:
        raise SystemExit(f"{label}: kernels not compiled ({sim.compile_info.message})")
    G, J = sim._kernels[:2]
    ratio = chord_stepper.kernel_cost(J) / chord_stepper.kernel_cost(G)
    print(f"{label}: {system.n_dof} + {system.n_con} unknowns, {len(grid) - 1} steps; Jacobian / residual "
          f"instructions {ratio:.1f} -> chosen k = {sim._chord.lookahead:g}", flush=True)
    steppers = {p: _stepper(sim, *POLICIES[p]) for p in POLICIES}
    own, times, trajs = sim._chord, {p: [] for p in POLICIES}, {}
    try:
        for p, st in steppers.items():        # one untimed run each: the trajectories and counts
            sim._chord = st
            trajs[p] = sim.run(pb.design0)
        for _ in range(rounds):
            for p, st in steppers.items():
                sim._chord = st
                c0 = time.process_time()
                sim.run(pb.design0)
                times[p].append(time.process_time() - c0)
    finally:
        sim._chord = own
    ref = trajs["before"].q
    base = statistics.median(times["before"])
    out = {}
    for p in POLICIES:
        med, st = statistics.median(times[p]), trajs[p].stats
        gap = float(np.abs(trajs[p].q - ref).max())
        counts = f"{st['jacobian_evaluations']:5d} J {st['residual_evaluations']:6d} R"
        print(f"  {p:<13} k {steppers[p].lookahead:>3g}: {counts}"
              f"  CPU {med:8.4f} s ({med / base:.3f} of before; quartiles {_quartiles(times[p], base)})"
              f"  max |q - q_before| {gap:.1e}", flush=True)
        out[p] = (med, st, gap)
    return out


def _quartiles(values, base: float) -> str:
    q = statistics.quantiles(values, n=4) if len(values) >= 2 else [values[0]] * 3
    return f"{q[0] / base:.3f}-{q[2] / base:.3f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="robot,four_bar,spatial", help="comma-separated: robot, four_bar, spatial, twin")
    ap.add_argument("--rounds", type=int, default=15, help="timed runs per policy, alternating (median), default 15")
    ap.add_argument("--n-sub", type=int, default=1, help="beam3d elements per design element of the spatial robot")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error(f"--rounds: must be >= 1, got {a.rounds}")
    for name in (n.strip() for n in a.only.split(",") if n.strip()):
        compare(name, a.n_sub, a.rounds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
