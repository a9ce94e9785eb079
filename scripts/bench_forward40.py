"""Cost of the forward constraint Jacobian of the robot's Eq. (22) at many design variables.

For the robot (problems/robot_2dof.py) with ``design_elements`` = 10 and ``wall_design`` on (40
variables, 20 beam elements, 1320 steps) it times, in CPU seconds of this process (the C compiler
runs in a child process and is excluded; a compile happens only when the cache misses):

* the simulator's build, one simulation;
* the build of the forward sensitivity function (:func:`casmbs.design.sensitivities.direct_sensitivity_function`:
  the SX kernel's size estimate, the element-mapped MX kernel, the chained mapaccums, dx_0/dd);
* one evaluation of the Jacobian (67 instants x 40 variables), the median of ``--repeat``,
  also as a ratio to one simulation of the same run.

    PYTHONPATH=$PWD python scripts/bench_forward40.py [--design-elements 10] [--walls on] [--repeat 3]

Measured (2 cores shared with other jobs, load about 3, 2026-12-15, CPU s; "before" is main at cd08e42
run with the same script):

    variables | simulation | sensitivity build before / after | Jacobian before / after (simulations)
           40 |      0.303 |                    27.4 / 2.29   | 1.429 (4.33) / 0.527 (1.74)
  4 (n_sub 1) |      0.066 |                    0.58 / 0.38   | 0.030 (0.40) / 0.023 (0.35)

Before, the 40-variable build spent (cProfile of the whole solve, loaded machine) 3.9 s on an SX kernel
it then discarded, 26 s on one mapaccum over 1320 steps and 17 s on the symbolic dx_0/dd.
"""
from __future__ import annotations

import argparse
import statistics
import time

from casmbs.design.problem import build_problem, load_problem_module
from casmbs.design.sensitivities import ConstraintSensitivities, direct_sensitivity_function


def cpu(f):
    t = time.process_time()
    out = f()
    return out, time.process_time() - t


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design-elements", type=int, default=10)
    ap.add_argument("--walls", choices=("on", "off"), default="on", help="wall_design (off: 2 per element)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    pb = build_problem(load_problem_module("problems/robot_2dof.py"), design_elements=args.design_elements,
                       wall_design=args.walls == "on")
    ev, t_sim_build = cpu(lambda: ConstraintSensitivities(pb, "eq22"))
    d = pb.design0
    X, _ = cpu(lambda: ev.trajectory(d))
    sims = [cpu(lambda: ev.sim.trajectory_function(d))[1] for _ in range(args.repeat)]
    f, t_build = cpu(lambda: direct_sensitivity_function(pb, "eq22", ev.sim))
    f(X, d)
    jacs = [cpu(lambda: f(X, d))[1] for _ in range(args.repeat)]
    sim, jac = statistics.median(sims), statistics.median(jacs)
    print(f"{len(pb.design_names)} design variables, "
          f"{len(ev.sim.t) - 1} steps (CPU s)")
    print(f"  simulator build       {t_sim_build:8.2f}")
    print(f"  simulation            {sim:8.3f}")
    print(f"  sensitivity build     {t_build:8.2f}")
    print(f"  Jacobian              {jac:8.3f}  ({jac / sim:.2f} simulations)")


if __name__ == "__main__":
    main()
