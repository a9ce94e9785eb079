"""The ``simulate`` job: one design simulated, its histories, plots and summary written.

Problem-agnostic: every formulation's measure, every output's history, and the paths
and deformed shapes of the problem's bodies (rigid shapes from :func:`body_shapes`);
where every section gives its area and second moment, the extreme-fibre stresses of every
beam's end sections (``stress_sigma1``, ``stress_sigma2`` in trajectory.npz, Pa) and, per body,
their histories and envelope (stress_histories.png, stress_envelope.png;
:mod:`casmbs.report.design_plots`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fem.assembly import assemble
from ..fem.joints import Revolute
from ..design.responses import instant_indices, measure_history, output_histories
from ..results import atomic_write_json, atomic_write_npz, design_fields
from ..dynamics.simulate import Simulator


def body_shapes(problem, traj, k: int):
    """Per body, (flexible node positions, rigid positions), (n,2) m, at instant k.

    Each body's rigid shape is its reference shape rotated by its root node's
    rotation; a body whose root is hinged to a node of an earlier body is placed at
    that node's rigid position, so the rigid robot stays a chain and magnified
    deformations stay connected.
    """
    model = problem.model
    hinged = {}
    for c in model.constraints:
        if isinstance(c, Revolute):
            hinged[c.nodes[1]] = c.nodes[0]
            hinged[c.nodes[0]] = c.nodes[1]
    rigid_at: dict = {}
    flex, rigid = [], []
    for b in problem.bodies:
        idx = [model.node_dofs(n) for n in b.nodes]
        xy = np.array([[traj.q[k, i[0]], traj.q[k, i[1]]] for i in idx])
        ref = np.array([[model.nodes[n].x, model.nodes[n].y] for n in b.nodes])
        a0 = traj.q[k, idx[0][2]] - model.nodes[b.nodes[0]].theta
        R = np.array([[np.cos(a0), -np.sin(a0)], [np.sin(a0), np.cos(a0)]])
        origin = rigid_at.get(hinged.get(b.nodes[0]), xy[0])
        shape = origin + (ref - ref[0]) @ R.T
        rigid_at.update({n: shape[i] for i, n in enumerate(b.nodes)})
        flex.append(xy)
        rigid.append(shape)
    return flex, rigid


def body_end_paths(problem, traj) -> dict:
    """{"<body> end (<node>)": (flexible (n,2), rigid (n,2))} of each body's last node over the run, m;
    the rigid position as in :func:`body_shapes`."""
    model = problem.model
    out = {}
    rigid = [body_shapes(problem, traj, k)[1] for k in range(len(traj.t))]
    for j, b in enumerate(problem.bodies):
        i = model.node_dofs(b.nodes[-1])
        out[f"{b.name} end ({b.nodes[-1]})"] = (traj.q[:, i[:2]], np.array([r[j][-1] for r in rigid]))
    return out


def ground_points(model) -> list:
    """(x, y) of the nodes pinned to the ground, m."""
    return [(model.nodes[c.nodes[0]].x, model.nodes[c.nodes[0]].y) for c in model.constraints
            if getattr(c, "kind", None) == "pin_ground"]


def run_simulation_job(problem, design, out: Path, magnification: float = 100.0) -> dict:
    from . import design_plots, plots

    out.mkdir(parents=True, exist_ok=True)
    system = assemble(problem.model)
    t_end = max(f.t_end for f in problem.formulations.values())
    sim = Simulator(system, problem.time_grid(t_end), problem.rho_inf, problem.start)
    traj = sim.run(design)
    hist = output_histories(problem, traj)
    measures, at_instants, instants, maxima, t_max = {}, {}, {}, {}, {}
    for name, form in problem.formulations.items():
        m = measure_history(problem, name, traj)
        idx = instant_indices(traj.t, form.instants)
        measures[name] = np.where(traj.t <= form.t_end + 1e-12, m, np.nan)
        at_instants[name], instants[name] = m[idx], np.asarray(form.instants)
        j = int(np.argmax(m[idx]))
        maxima[name], t_max[name] = float(1e3 * m[idx][j]), float(form.instants[j])
    arrays = traj.to_npz_dict()
    arrays.update({f"out_{k}": v for k, v in hist.items()})
    arrays.update({f"measure_{k}": v for k, v in measures.items()})
    stress = design_plots.stress_histories(problem, system, traj)
    if stress is not None:
        arrays.update(stress_sigma1=stress["sigma1"], stress_sigma2=stress["sigma2"])
    atomic_write_npz(out / "trajectory.npz", arrays)

    limit = min(f.limit for f in problem.formulations.values())
    plots.plot_measures(out / "measures.png", traj.t, measures, instants, at_instants, limit)
    if problem.bodies:
        plots.plot_paths(out / "paths.png", body_end_paths(problem, traj), ground_points(problem.model))
        ks = np.linspace(0, len(traj.t) - 1, 6).astype(int)
        frames = []
        for k in ks:
            f, r = body_shapes(problem, traj, k)
            frames.append((f"t = {traj.t[k]:.2f} s", f, r))
        plots.plot_deformed(out / "deformed.png", frames, magnification)
    max_stress = None
    if stress is not None and problem.bodies:
        members = design_plots.member_stresses(problem, stress)
        design_plots.plot_stress(out / "stress_histories.png", out / "stress_envelope.png", traj.t, members,
                                 problem.params.get("allowable"))
        max_stress = {name: float(1e-6 * m["history"].max()) for name, m in members.items()}

    summary = {
        "problem": problem.name, "params": problem.params,
        **design_fields(problem, design),
        "mass_kg": float(system.structural_mass(design)),
        "max_constraint_mm": maxima, "max_constraint_time_s": t_max,
        "steps": int(len(traj.t) - 1), "h": problem.h,
        "wall_time_s": traj.stats["wall_time_s"], "build_time_s": sim.build_time_s,
        "stepper": traj.stats.get("stepper", traj.stats["path"]), "path": traj.stats["path"],
    }
    if max_stress is not None:
        summary["max_stress_MPa"] = max_stress
    # the animation (casmbs.report.viewer_pages; None without Plotly, the view extra)
    from .viewer_pages import write_motion_page
    page = write_motion_page(out / "motion.html", problem, traj, "design", magnification)
    summary["motion_html"] = None if page is None else page.name
    atomic_write_json(out / "summary.json", summary)
    return summary
