"""The robot's structure and motion optimized together (simultaneous method, free drives), against the
fixed Eq. (21) motion.

Both problems: problems/robot_2dof.py with ``hold_after_T=true`` (the convention check
``tip_held_after_T``: Eq. (21) over [0, T], the tip held at D(T) after T) and
``rigid_reference=nodal`` (the Eq. 22 measure with the rigid positions from the drive nodes'
angles in q, equal to the default measure under the prescribed motion), Eq. (22) at its
instants, solved by the simultaneous method from the problem's start design.

* fixed: the prescribed Eq. (21) motion (the NLP of ``casmbs solve ... --method simultaneous``);
* co-designed: both drives (``theta1(t)``, ``link-2 absolute angle(t)``) free at every step in
  (0, T), rest to rest to the same end angles (``transcription.free_until = T``), the drive
  accelerations bounded by the peaks of the prescribed motion (``free_acc_factor``, default 1).

Each optimum is re-simulated by the ordinary careful simulator (the co-designed one with the
optimized drive angles, :func:`casmbs.methods.free_drives.resimulation_problem`), at the formulation's
instants and at every step. The cost of the same co-design by the nested method is estimated
from measured gradient times at the fixed optimum (:class:`casmbs.design.sensitivities.ConstraintSensitivities`):
forward sensitivities cost one direction per variable (4 diameters + every free drive value), the
discrete adjoint one sweep per constraint value. Times: CPU seconds of this process (wall in brackets;
the machine is shared). Writes docs/figures/codesign_robot.png (or --figure) and prints README text.

    PYTHONPATH=$PWD python scripts/codesign_robot.py [--small] [--acc-factor 1] [--figure PATH] [--no-nested]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble
from casmbs.methods import free_drives as fdm
from casmbs.methods import simultaneous
from casmbs.report.solve_job import Hooks

ROOT = Path(__file__).resolve().parents[1]
DRIVES = ("theta1(t)", "link-2 absolute angle(t)")
#: --small: a short rest-to-rest sweep (the peak accelerations of Eq. 21 at T = 0.5 s), as tests/test_codesign.py
SMALL = {"h": 4e-3, "n_sub": 1, "T": 0.2, "amplitude": 0.08, "eq22_t_end": 0.26, "eq23_t_end": 0.2, "output_dt": 0.02}


def timed(fn):
    c, w = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c, time.perf_counter() - w


def resimulate(problem, result) -> dict:
    """Careful simulation of the result (its optimized drives, if any): the measure (mm) at every step."""
    pb = fdm.resimulation_problem(problem, result)
    system = assemble(pb.model)
    t = np.asarray(result.arrays["t"])
    traj = Simulator(system, t, pb.rho_inf, pb.start, compile=False).run(result.design, careful=True)
    m = 1e3 * measure_history(pb, "eq22", traj)
    form = pb.formulation("eq22")
    idx = np.rint(np.asarray(form.instants) / pb.h).astype(int)
    theta = [system.model.node_dofs(n)[2] for n in ("L1_0", "L2_0")]
    return {"traj": traj, "measure": m, "max_instants": float(m[idx].max()), "max_steps": float(m.max()),
            "t_max_steps": float(t[int(np.argmax(m))]), "drives": traj.q[:, theta],
            "q_gap": float(np.abs(traj.q - result.arrays["q"]).max())}


def nested_estimate(problem, design, n_free: int) -> dict:
    """CPU times (s) at ``design``: a simulation, the 67-value Jacobian by forward sensitivities (4 directions)
    and by the discrete adjoint; each after a first (building) call."""
    from casmbs.design.sensitivities import ConstraintSensitivities

    ev = ConstraintSensitivities(problem, "eq22")
    out = {"n_values": ev.n_instants, "n_design": len(design), "n_free": n_free}
    d = problem.check_design(design)
    ev.values(d)
    _, out["sim_s"], _ = timed(lambda: ev.sim.packed(d))      # ev.values keeps the trajectory: time the simulator
    for mode in ("forward", "discrete_adjoint"):
        ev.jacobian(design, mode)
        _, out[f"{mode}_s"], _ = timed(lambda: ev.jacobian(design, mode))
    nv = len(design) + n_free
    out["forward_per_iteration_s"] = out["forward_s"] / len(design) * nv
    return out


def plot(path: Path, problem, runs: dict, L: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(17, 4.2))
    style = {"fixed": ("C0", "Eq. (21), fixed"), "codesign": ("C3", "co-designed")}
    names = ("theta1", "link-2 angle")
    for key, run in runs.items():
        col, lab = style[key]
        t, dr = run["res"].arrays["t"], run["sim"]["drives"]
        for j, ls in ((0, "-"), (1, "--")):
            ax[0].plot(t, np.degrees(dr[:, j] - dr[0, j]), color=col, ls=ls, label=f"{names[j]}, {lab}")
        ax[2].plot(t, run["sim"]["measure"], color=col, label=f"{lab}: {run['res'].mass_kg:.4f} kg")
        tip = L * np.column_stack([np.cos(dr[:, 0]) + np.cos(dr[:, 1]), np.sin(dr[:, 0]) + np.sin(dr[:, 1])])
        ax[3].plot(tip[:, 0], tip[:, 1], color=col, label=lab)
    t = runs["fixed"]["res"].arrays["t"]
    diff = np.degrees(runs["codesign"]["sim"]["drives"] - runs["fixed"]["sim"]["drives"])
    for j, ls in ((0, "-"), (1, "--")):
        ax[1].plot(t, diff[:, j], color="C3", ls=ls, label=names[j])
    T = problem.params["T"]
    for a in ax[:3]:
        a.axvline(T, color="0.6", lw=0.8)
        a.set_xlabel("t [s]")
    ax[2].axhline(1e3 * problem.formulation("eq22").limit, color="k", lw=0.8, ls=":")
    ax[0].set_ylabel("drive angle - angle at t = 0 [deg]")
    ax[1].set_ylabel("co-designed - Eq. (21) [deg]")
    ax[2].set_ylabel("sqrt(dyA^2 + dytip^2) [mm]")
    ax[3].set_xlabel("rigid tip x [m]")
    ax[3].set_ylabel("rigid tip y [m]")
    ax[3].set_aspect("equal", "datalim")
    for a in ax:
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    ax[0].set_title("drive angles (absolute, inertial frame)")
    ax[1].set_title("change of the motion")
    ax[2].set_title("Eq. (22) measure, re-simulated, every step")
    ax[3].set_title("rigid tip path (from the drive angles)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--acc-factor", type=float, default=1.0)
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "codesign_robot.png"))
    ap.add_argument("--no-nested", action="store_true", help="skip the nested cost estimate")
    ap.add_argument("--start", choices=("problem", "fixed"), default="problem",
                    help="co-design from the problem's start design (default) or from the fixed-motion optimum "
                         "(Ipopt mu_init = 1e-4 there, as after a scaled start; measured: it creeps, more than 320 "
                         "iterations with the adjoint-consistent Hessian against 131 from the start design)")
    ap.add_argument("--max-iter", type=int, default=500, help="Ipopt iterations of the co-design")
    ap.add_argument("--instants", choices=("steps", "paper"), default="steps",
                    help="Eq. (22) at every step (output_dt = h, default) or at the paper's 0.01 s instants")
    args = ap.parse_args()
    robot = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    sets = {**(SMALL if args.small else {}), "hold_after_T": True, "rigid_reference": "nodal"}
    paper = robot.build(**sets)
    problem = paper if args.instants == "paper" else robot.build(**{**sets, "output_dt": paper.h})
    T = problem.params["T"]
    # both with Ipopt (free drives need it; the fixed motion too, so that the two are solved alike)
    opts = {"fixed": {"solver": "ipopt"}, "codesign": {"transcription.free_drives": ",".join(DRIVES), "transcription.free_until": str(T),
                                      "transcription.free_acc_factor": str(args.acc_factor)}}
    opts["codesign"]["max_iter"] = str(args.max_iter)
    runs = {}
    for key, o in opts.items():
        start = problem.design0
        if key == "codesign" and args.start == "fixed":
            start = runs["fixed"]["res"].design
            o.update(mu_init="1e-4", feasible_start="false")     # it sits on the limit (to 1e-8)
        print(f"== {key}: simultaneous from {np.round(1e3 * start, 4).tolist()} mm, options {o}", flush=True)
        progress = (lambda m: print(m, flush=True) if m.strip().startswith("iter") and
                    int(m.split()[1]) % 10 == 0 else None)
        res, cpu, wall = timed(lambda: simultaneous.solve(problem, "eq22", start, o, Hooks(progress=progress)))
        sim = resimulate(problem, res)
        runs[key] = {"res": res, "cpu": cpu, "wall": wall, "sim": sim}
        tm = res.extra["timings"]
        print(f"   {res.status}: mass {res.mass_kg:.4f} kg, design {np.round(1e3 * res.design, 2).tolist()} mm, "
              f"{res.iterations} iterations, NLP {res.extra['nlp']['variables']} variables, "
              f"{cpu:.1f} s CPU ({wall:.1f} s wall; Ipopt {tm['solver_s']:.1f} s wall)")
        print(f"   max Eq. (22): NLP {res.extra['nlp_max_constraint_mm']:.7f} mm, re-simulated "
              f"{sim['max_instants']:.7f} mm at the instants (difference "
              f"{abs(sim['max_instants'] - res.extra['nlp_max_constraint_mm']):.1e} mm), "
              f"{sim['max_steps']:.4f} mm at every step (t = {sim['t_max_steps']:.4f} s); "
              f"largest |q_sim - q_NLP| {sim['q_gap']:.1e}", flush=True)
    fixed, co = runs["fixed"], runs["codesign"]
    n_free = int(co["res"].extra["free_drives"]["free_instants"]) * len(DRIVES)
    dq = np.degrees(np.abs(co["sim"]["drives"] - fixed["sim"]["drives"]).max(axis=0))
    print(f"largest drive change: theta1 {dq[0]:.2f} deg, link-2 {dq[1]:.2f} deg; {n_free} free drive values")
    plot(Path(args.figure), problem, runs, problem.params["link_length"])
    print(f"wrote {args.figure}")
    est = None
    if not args.no_nested:
        # gradient times on the paper's instants (the adjoint's cost grows with the values: one seed each)
        est, _, _ = timed(lambda: nested_estimate(paper, fixed["res"].design, n_free))
        est["n_values_codesign"] = len(problem.formulation("eq22").instants)
        est["adjoint_per_iteration_s"] = est["discrete_adjoint_s"] / est["n_values"] * est["n_values_codesign"]
        print(f"nested gradients at the fixed optimum (CPU): simulation {est['sim_s']:.4f} s, {est['n_values']}-value "
              f"Jacobian by forward sensitivities {est['forward_s']:.4f} s ({est['n_design']} directions), by the "
              f"discrete adjoint {est['discrete_adjoint_s']:.4f} s; the co-design's {est['n_values_codesign']} x "
              f"{est['n_design'] + n_free} Jacobian: forward {est['forward_per_iteration_s']:.1f} s, adjoint "
              f"{est['adjoint_per_iteration_s']:.1f} s per iteration")
    readme(problem, fixed, co, n_free, dq, est, args)


def readme(problem, fixed, co, n_free, dq, est, args) -> None:
    f, c = fixed["res"], co["res"]
    n_inst = len(problem.formulation("eq22").instants)
    where = "at every step" if args.instants == "steps" else "at the paper's instants"
    grid = f"{len(f.arrays['t']) - 1} steps" + (" (--small)" if args.small else "")
    lines = [
        "### Structure and motion optimized together (simultaneous only)",
        "",
        f"With `transcription.free_drives` the prescribed drive angles become NLP variables at every step "
        f"(`casmbs.methods.free_drives`). Here both hinge drives of the robot are free over (0, T): {n_free} drive "
        f"values, rest to rest to the angles of Eq. (21) at T and held after T (`hold_after_T=true`), the drive "
        f"accelerations bounded by the peaks of Eq. (21) (`transcription.free_acc_factor={args.acc_factor:g}`), "
        f"Eq. (22) {where} ({n_inst} instants) with the rigid positions from the drive angles "
        f"(`rigid_reference=nodal`), {grid}; the fixed motion from the start design (50 mm), the co-design "
        f"{'from the fixed-motion optimum' if args.start == 'fixed' else 'from the start design'} (CPU seconds of "
        f"the whole solve, shared 2-core machine):",
        "",
        "| motion | mass [kg] | design [mm] | Ipopt iterations | NLP variables | CPU [s] | max Eq. (22): NLP / re-simulated [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    for lab, run in (("Eq. (21), fixed", fixed), ("co-designed", co)):
        r, s = run["res"], run["sim"]
        lines.append(f"| {lab} | {r.mass_kg:.4f} | {', '.join(f'{x:.2f}' for x in 1e3 * r.design)} | {r.iterations} | "
                     f"{r.extra['nlp']['variables']} | {run['cpu']:.0f} | {r.extra['nlp_max_constraint_mm']:.6f} / "
                     f"{s['max_instants']:.6f} |")
    gap = abs(co["sim"]["max_instants"] - c.extra["nlp_max_constraint_mm"])
    lines += [
        "",
        f"The co-designed structure is {100 * (1 - c.mass_kg / f.mass_kg):.1f} % lighter; its motion departs from "
        f"Eq. (21) by up to {dq[0]:.2f} deg (theta1) and {dq[1]:.2f} deg (link 2). The careful simulator, driven "
        f"through the optimized angles (`free_drives.resimulation_problem`: the prescribed function plus a "
        f"piecewise-linear interpolant of the changes on the steps, so that its constraint rows see the NLP's drive "
        f"data exactly), reproduces the NLP's maximum to {gap:.0e} mm and its trajectory to "
        f"{co['sim']['q_gap']:.0e} (m, rad). `casmbs solve` re-simulates the same way. Figure "
        f"docs/figures/codesign_robot.png: the drive angles, the Eq. (22) measure at every step, the rigid tip path.",
    ]
    if est is not None:
        nv = est["n_design"] + n_free
        lines += [
            "",
            f"The nested method cannot follow at this cost: each iteration needs the {est['n_values_codesign']} x {nv} "
            f"constraint Jacobian. Measured at the fixed optimum (CPU, {est['n_values']} instants): a simulation "
            f"{est['sim_s']:.3f} s, forward sensitivities {est['forward_s'] / est['n_design']:.3f} s per variable, the "
            f"discrete adjoint {est['discrete_adjoint_s'] / est['n_values']:.3f} s per constraint value; so "
            f"{est['forward_per_iteration_s']:.0f} s (forward, {nv} variables) or {est['adjoint_per_iteration_s']:.0f} s "
            f"(adjoint, {est['n_values_codesign']} values) per iteration, against {co['cpu']:.0f} s CPU for the whole "
            f"simultaneous co-design ({fixed['cpu']:.0f} s for the fixed motion): the gradients alone of "
            f"{co['cpu'] / min(est['forward_per_iteration_s'], est['adjoint_per_iteration_s']):.0f} nested iterations "
            f"cost as much. casmbs' nested method has no drive "
            f"parameters (`transcription.free_drives` with another method is an InputError), and its quasi-Newton "
            f"SQP would search {nv} variables.",
        ]
    lines += ["", "    PYTHONPATH=$PWD python scripts/codesign_robot.py" + (" --small" if args.small else "")]
    print("\n---- README text ----\n" + "\n".join(lines))


if __name__ == "__main__":
    main()
