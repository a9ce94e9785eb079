"""The robot's continuum link 2 at many densities: build, one simulation, one adjoint gradient, memory.

    python scripts/bench_topology_scale.py --nx 100 --ny 20 [--small] [--repeat 2]

problems/robot_topology.py with ``density_map=outside`` (the Model's variables are the physical
densities, so the kernels do not contain the filter). Prints, CPU seconds of the process (children
included: the C compiler) and the peak RSS after each stage: the problem's build, the KS(Eq. 22)
evaluator with its simulator (compiled step kernels), ``--repeat`` simulations, the adjoint
gradient's build and ``--repeat`` gradients (each at a new design, so the simulation is included), and
the gradient's cost in simulations of the same run. One core (OMP/OPENBLAS threads 1).

``--sweep``: the adjoint's backward sweep (``casmbs.design.adjoint.adjoint_function``): ``auto`` (the loop over
compiled step partials, ``casmbs/design/adjoint_loop.py``, for the continuum link), or ``mapaccum`` (the graph of
one kernel per step it replaced; 9.2 GB to build at 100 x 20). The loop's counts (factorizations, corrections)
and CPU split are printed with each gradient.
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


def cpu() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nx", type=int, default=100)
    ap.add_argument("--ny", type=int, default=20)
    ap.add_argument("--small", action="store_true", help="the SMALL time grid (h 2 ms, up to 0.2 s)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--ks-rho", type=float, default=100.0)
    ap.add_argument("--sweep", choices=("auto", "loop", "mapaccum"), default="auto",
                    help="the adjoint's backward sweep (default auto)")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from casmbs.design import adjoint
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.problem import load_problem_module
    from casmbs.design.sensitivities import evaluator

    mod = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
    over = dict(mod.SMALL) if args.small else {}
    over.update(nx=args.nx, ny=args.ny, density_map="outside")
    rows = []

    def stage(name, c0, t0, **extra):
        row = {"stage": name, "cpu_s": cpu() - c0, "wall_s": time.perf_counter() - t0, "peak_rss_mb": peak_mb()}
        row.update(extra)
        rows.append(row)
        print(f"{name:<34s} CPU {row['cpu_s']:8.1f} s  wall {row['wall_s']:8.1f} s  peak RSS {row['peak_rss_mb']:7.0f} MB"
              + "".join(f"  {k} {v}" for k, v in extra.items()), flush=True)
        return row

    c0, t0 = cpu(), time.perf_counter()
    problem = mod.build(**over)
    n = problem.design0.size
    stage("problem build", c0, t0, densities=n, dofs=problem.model.n_dof)
    c0, t0 = cpu(), time.perf_counter()
    ev = evaluator(problem, "eq22", Aggregation("ks", args.ks_rho).validate())
    stage("simulator build (+compile)", c0, t0, steps=len(ev.sim.t) - 1)
    rng = np.random.default_rng(0)
    designs = [np.clip(0.5 + 0.1 * rng.standard_normal(n), problem.lower, problem.upper) for _ in range(2 * args.repeat + 1)]
    sims = []
    for k in range(args.repeat):
        c0, t0 = cpu(), time.perf_counter()
        val = ev.values(designs[k])
        sims.append(stage(f"simulation {k + 1}", c0, t0, ks_over_limit=round(float(val[0]) / ev.form.limit, 6))["cpu_s"])
    c0, t0 = cpu(), time.perf_counter()
    grad_fn = (ev.function("discrete_adjoint") if args.sweep == "auto"
               else adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep=args.sweep))
    stage("adjoint build", c0, t0, sweep=type(grad_fn).__name__)
    grads = []
    for k in range(args.repeat):
        d = designs[args.repeat + k]
        c0, t0 = cpu(), time.perf_counter()
        ev.values(d)
        J = np.asarray(grad_fn(ev.trajectory(d), d)[1])
        stats = getattr(getattr(grad_fn, "sweep", None), "stats", {})
        extra = {k: (round(v, 2) if isinstance(v, float) else v) for k, v in stats.items()}
        grads.append(stage(f"gradient {k + 1} (simulation incl.)", c0, t0, grad_norm=float(np.linalg.norm(J)),
                           **extra)["cpu_s"])
    ratio = min(grads) / min(sims)
    print(f"\n{args.nx} x {args.ny} = {n} densities, {problem.model.n_dof} dofs: one gradient (simulation included) = "
          f"{ratio:.2f} simulations (min CPU over {args.repeat})")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"nx": args.nx, "ny": args.ny, "small": args.small, "stages": rows,
                                        "gradient_over_simulation": ratio}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
