"""The ``simulate`` job: one design simulated, its histories, plots and summary written.

Problem-agnostic: every formulation's measure, every output's history, and the paths
and deformed shapes of the mechanism (:func:`scene`); where every section gives its area and
second moment, the extreme-fibre stresses of every beam's end sections (``stress_sigma1``,
``stress_sigma2`` in trajectory.npz, Pa) and, per body, their histories and envelope
(stress_histories.png, stress_envelope.png; :mod:`casmbs.report.design_plots`).

Deformed shapes. The rigid reference of every node is the rigid motion of the model's own
joints and drives (:func:`casmbs.dynamics.rigid.solve_rigid`, or the problem's own ``rigid_reference``:
:meth:`casmbs.design.problem.DesignProblem.rigid_motion`, the reference of
:class:`casmbs.dynamics.rigid.Outputs`), so a deviation drawn is a deviation measured::

    p_drawn = p_rigid + magnification (p_flexible - p_rigid)

The members drawn are the problem's ``bodies`` (node chains), or without them every beam of
the model; joints (ground pins, hinges, prismatic guides, any other joint between two
nodes, drives of one node), spring-dampers and masses (point masses, rigid bodies) are drawn at their nodes'
drawn positions. Where the rigid motion cannot be solved (a mechanism not kinematically
determined by its drives), the shapes are drawn undeformed-magnified (flexible only), a
warning is logged and ``summary.json`` says so under ``plots``.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..design.responses import instant_indices, measure_history, output_histories
from ..dynamics.simulate import Simulator
from ..errors import CasmbsError, InputError
from ..fem.assembly import assemble
from ..fem.joints import GroundPin, Prismatic, Revolute, Weld
from ..fem.model3d import SpatialModel
from ..results import atomic_write_json, atomic_write_npz, constraint_unit, design_fields

log = logging.getLogger(__name__)


def members(problem) -> list:
    """[(label, node-name chain)] to draw: the problem's bodies, else every beam, labelled by its rigid body
    (:func:`casmbs.report.design_plots.members_of`)."""
    from .design_plots import members_of

    if problem.bodies:
        return [(b.name, tuple(b.nodes)) for b in problem.bodies]
    beams = {b.name: b for b in problem.model.beams}
    return [(m.name, (beams[e].node1, beams[e].node2)) for m in members_of(problem) for e in m.beams]


def rigid_reference(problem, t):
    """(:class:`~casmbs.dynamics.rigid.RigidMotion` on ``t``, None) or (None, why it cannot be solved)."""
    try:
        return problem.rigid_motion(t), None
    except (CasmbsError, RuntimeError, ValueError) as exc:
        return None, f"{exc.__class__.__name__}: {exc}"


def node_positions(problem, traj, rigid, k: int) -> tuple:
    """({node: flexible (x, y)}, {node: rigid (x, y)}) in m at instant ``k``; rigid = flexible without a reference."""
    model = problem.model
    flex = {n: traj.q[k, model.node_dofs(n)[:2]].astype(float) for n in model.nodes}
    if rigid is None:
        return flex, dict(flex)
    return flex, {n: np.asarray(rigid.position(n)[k], dtype=float) for n in model.nodes}


def glyphs(problem, drawn: dict, rigid, k: int, size: float) -> dict:
    """What the mechanism holds besides its members, at the drawn positions ``drawn`` {node: (x, y)} (m):
    {"ground": [(x, y)], "hinge": [(x, y)], "drive": [(x, y)], "guide": [((x1, y1), (x2, y2))], "link": [...],
    "spring": [...], "mass": [(x, y)], "rigid_body": [(x, y)]}; a guide is a segment of length ``size`` (m) along its axis."""
    model = problem.model
    out = {k_: [] for k_ in ("ground", "hinge", "drive", "guide", "link", "spring", "mass", "rigid_body")}
    for c in model.constraints:
        if isinstance(c, GroundPin):
            out["ground"].append(tuple(drawn[c.node]))
        elif isinstance(c, Revolute):
            out["hinge"].append(tuple(drawn[c.a]))
        elif isinstance(c, Prismatic):
            ax = np.asarray(c.axis, dtype=float) / np.linalg.norm(c.axis)
            if c.frame is not None and rigid is not None:
                a = rigid.rotation(c.frame)[k] - model.nodes[c.frame].theta
                ax = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ ax
            p = np.asarray(drawn[c.node])
            out["guide"].append((tuple(p - 0.5 * size * ax), tuple(p + 0.5 * size * ax)))
        elif not isinstance(c, Weld) and len(c.nodes) == 2:          # a distance link, a relative drive
            out["link"].append((tuple(drawn[c.nodes[0]]), tuple(drawn[c.nodes[1]])))
        elif len(c.nodes) == 1:                                       # a prescribed rotation or position
            out["drive"].append(tuple(drawn[c.nodes[0]]))
    for ld in model.loads:
        if type(ld).__name__ == "SpringDamper":
            out["spring"].append((tuple(drawn[ld.a]), tuple(drawn[ld.b])))
    out["mass"] = [tuple(drawn[m.node]) for m in model.masses]
    out["rigid_body"] = [tuple(drawn[rb.node]) for rb in model.rigid_bodies]
    return out


def frame(problem, traj, rigid, k: int, magnification: float) -> tuple:
    """(label, [flexible (n,2)], [rigid (n,2)], glyphs) of instant ``k``
    (:func:`casmbs.report.plots.plot_deformed`)."""
    flex, rig = node_positions(problem, traj, rigid, k)
    drawn = {n: rig[n] + magnification * (flex[n] - rig[n]) for n in flex}
    chains = members(problem)
    xy = np.array(list(rig.values()))
    size = 0.1 * float(np.max(np.ptp(xy, axis=0))) if len(xy) > 1 else 0.1
    return (f"t = {traj.t[k]:.2f} s", [np.array([flex[n] for n in c]) for _, c in chains],
            [np.array([rig[n] for n in c]) for _, c in chains], glyphs(problem, drawn, rigid, k, size or 0.1))


def end_paths(problem, traj, rigid) -> dict:
    """{"<member> end (<node>)": (flexible (n,2), rigid (n,2))} of each member's last node over the run, m."""
    out = {}
    for label, chain in members(problem)[:8]:
        n = chain[-1]
        i = problem.model.node_dofs(n)
        flex = traj.q[:, i[:2]]
        out[f"{label} end ({n})"] = (flex, flex if rigid is None else rigid.position(n))
    return out


def ground_points(model) -> list:
    """(x, y) of the nodes pinned to the ground, m."""
    return [tuple(c.point) if c.point is not None else (model.nodes[c.node].x, model.nodes[c.node].y)
            for c in model.constraints if isinstance(c, GroundPin)]


#: the files a simulation job may write (removed first: none of an earlier run stays beside a new one)
OUTPUT_FILES = ("summary.json", "trajectory.npz", "measures.png", "paths.png", "deformed.png", "stress_histories.png",
                "stress_envelope.png")


def run_simulation_job(problem, design, out: Path, magnification: float = 100.0) -> dict:
    from . import design_plots, plots

    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUT_FILES:
        (out / name).unlink(missing_ok=True)
    system = assemble(problem.model)
    t_end = max(f.t_end for f in problem.formulations.values())
    sim = Simulator(system, problem.time_grid(t_end), problem.rho_inf, problem.start)
    traj = sim.run(design)
    hist = output_histories(problem, traj)
    measures, at_instants, instants, maxima, t_max, units = {}, {}, {}, {}, {}, {}
    for name, form in problem.formulations.items():
        m = measure_history(problem, name, traj)
        idx = instant_indices(traj.t, form.instants)
        measures[name] = np.where(traj.t <= form.t_end + 1e-12, m, np.nan)
        at_instants[name], instants[name] = m[idx], np.asarray(form.instants)
        j = int(np.argmax(m[idx]))
        units[name] = constraint_unit(form)
        maxima[name], t_max[name] = float(m[idx][j]) * (1e3 if units[name] == "mm" else 1.0), float(form.instants[j])
    arrays = traj.to_npz_dict()
    arrays.update({f"out_{k}": v for k, v in hist.items()})
    arrays.update({f"measure_{k}": v for k, v in measures.items()})
    stress = design_plots.stress_histories(problem, system, traj)
    if stress is not None:
        arrays.update(stress_sigma1=stress["sigma1"], stress_sigma2=stress["sigma2"])
    atomic_write_npz(out / "trajectory.npz", arrays)

    limits = {n: f.limit for n, f in problem.formulations.items()}
    plots.plot_measures(out / "measures.png", traj.t, measures, instants, at_instants, limits, units)
    notes = shape_plots(problem, traj, out, magnification)
    max_stress = None
    if stress is not None:
        members_ = design_plots.member_stresses(problem, stress)
        design_plots.plot_stress(out / "stress_histories.png", out / "stress_envelope.png", traj.t, members_,
                                 problem.params.get("allowable"))
        max_stress = {name: float(1e-6 * m["history"].max()) for name, m in members_.items()}

    summary = {
        "problem": problem.name, "params": problem.params,
        **design_fields(problem, design),
        "mass_kg": float(system.structural_mass(design)),
        "max_constraint": maxima, "constraint_unit": units,
        "max_constraint_mm": {n: v for n, v in maxima.items() if units[n] == "mm"},
        "max_constraint_time_s": t_max,
        "steps": int(len(traj.t) - 1), "h": problem.h,
        "wall_time_s": traj.stats["wall_time_s"], "build_time_s": sim.build_time_s,
        "stepper": traj.stats.get("stepper", traj.stats["path"]), "path": traj.stats["path"],
        "plots": notes,
    }
    if max_stress is not None:
        summary["max_stress_MPa"] = max_stress
    # the animation (casmbs.report.viewer_pages; None without Plotly, the view extra)
    from .viewer_pages import write_motion_page
    try:
        page = write_motion_page(out / "motion.html", problem, traj, "design", magnification)
    except InputError as exc:           # e.g. no rigid reference to draw the motion about
        page = None
        notes["motion.html"] = f"not written: {exc}"
        log.warning("simulate: motion.html not written: %s", exc)
    summary["motion_html"] = None if page is None else page.name
    atomic_write_json(out / "summary.json", summary)
    return summary


def shape_plots(problem, traj, out: Path, magnification: float) -> dict:
    """paths.png and deformed.png; {file: note} where something could not be drawn (also logged)."""
    from . import plots

    notes = {}
    if isinstance(problem.model, SpatialModel):     # the planar drawings; a spatial motion is drawn in motion.html
        for name in ("paths.png", "deformed.png"):
            notes[name] = "not drawn: a spatial model (its motion is drawn in 3-D in motion.html)"
        return notes
    if not problem.model.beams:
        for name in ("paths.png", "deformed.png"):
            notes[name] = "not drawn: the model has no beams"
        log.warning("simulate: the model has no beams; paths.png and deformed.png not drawn")
        return notes
    rigid, why = rigid_reference(problem, traj.t)
    if rigid is None:
        msg = f"drawn without a rigid reference (flexible shapes only, not magnified): {why}"
        log.warning("simulate: %s", msg)
        notes.update({"paths.png": msg, "deformed.png": msg})
        magnification = 1.0
    plots.plot_paths(out / "paths.png", end_paths(problem, traj, rigid), ground_points(problem.model))
    ks = np.linspace(0, len(traj.t) - 1, 6).astype(int)
    fitted = fitted_magnification(problem, traj, rigid, ks, magnification)
    if fitted < magnification:
        msg = (f"deformation magnified x{fitted:g}, not x{magnification:g}: the largest deviation drawn stays "
               f"within {MAX_DRAWN_FRACTION:g} of the mechanism's size")
        log.warning("simulate: %s", msg)
        notes["deformed.png"] = msg
        magnification = fitted
    frames = [frame(problem, traj, rigid, k, magnification) for k in ks]
    plots.plot_deformed(out / "deformed.png", frames, magnification, rigid_reference_drawn=rigid is not None)
    return notes


#: the largest magnified deviation drawn, as a fraction of the mechanism's size (its rigid extent)
MAX_DRAWN_FRACTION = 0.5


def fitted_magnification(problem, traj, rigid, ks, magnification: float) -> float:
    """``magnification``, or less (two significant digits, rounded down) where the largest deviation
    at the instants ``ks`` times it would exceed :data:`MAX_DRAWN_FRACTION` of the rigid extent."""
    if rigid is None:
        return magnification
    dev, size = 0.0, 0.0
    for k in ks:
        flex, rig = node_positions(problem, traj, rigid, int(k))
        dev = max(dev, max(float(np.linalg.norm(flex[n] - rig[n])) for n in flex))
        xy = np.array(list(rig.values()))
        size = max(size, float(np.max(np.ptp(xy, axis=0))))
    if dev <= 0 or magnification * dev <= MAX_DRAWN_FRACTION * size:
        return magnification
    m = MAX_DRAWN_FRACTION * size / dev
    e = 10.0 ** (np.floor(np.log10(m)) - 1)
    return max(float(np.floor(m / e) * e), 1.0) if m >= 1 else float(np.floor(m / e) * e)


def body_shapes(problem, traj, k: int, rigid=None) -> tuple:
    """([flexible (n,2)], [rigid (n,2)]) of every member at instant ``k``, m; the rigid shapes from the
    rigid motion on ``traj.t[:k + 1]`` (:func:`rigid_reference`) unless ``rigid`` is given; flexible
    where it cannot be solved."""
    if rigid is None:
        rigid = rigid_reference(problem, traj.t[:k + 1])[0]
    _, flex, rig, _ = frame(problem, traj, rigid, k, 1.0)
    return flex, rig
