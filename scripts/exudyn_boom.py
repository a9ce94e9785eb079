"""Independent check of problems/luffing_boom.py: the same boom and cylinder in Exudyn, and a comparison.

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6). The module imports
without exudyn; only :func:`simulate_exudyn` needs it. Nothing here imports casmbs except
:func:`casmbs_run` (the comparison in ``main``).

Model (SI units), the specification of problems/luffing_boom.py written again from scratch
---------------------------------------------------------------------------------------
* a steel boom (E 210e9, rho 7850) of 2 m on a ground pivot O = (0, 0), horizontal at t = 0, a hollow
  rectangle of width 40 mm, wall 2 mm and height h1 (root half) and h2 (tip half), ``n_sub`` elements
  per half; a 20 kg point mass at the tip, gravity 9.81 along -y;
* the cylinder from the ground point G = (0.7, -0.5) to the boom point C at 1 m, its length prescribed:
  L(t) = L_0 + (L_1 - L_0) s(t/T), s(u) = u - sin(2 pi u)/(2 pi) for u < 1, then 1; T = 0.6 s,
  L_0 = |C_0 - G|, L_1 the length at the boom angle 25 deg;
* static equilibrium at t = 0, then generalized-alpha (h, rho_inf = 0.5) to t_end;
* measure: |tip - rigid tip| (m), the rigid boom angle from the triangle O, G, C in closed form:
  G . (cos a, sin a) = (r^2 + |G|^2 - L^2) / (2 r), a = atan2(G_y, G_x) + acos(that / |G|).

Element: ``ObjectANCFCable2D`` (Euler-Bernoulli, cubic Hermite ANCF, geometrically nonlinear,
consistent mass, no rotary inertia), as in scripts/exudyn_four_bar.py. The cylinder is the index-3
constraint (|p_C - G|^2 - L(t)^2) / (2 L(t)) = 0 written as an ``ObjectConnectorCoordinateVector`` with
user functions that receive the time (Exudyn's ``ObjectConnectorDistance`` keeps a constant distance;
changing it in a pre-step function would lag the drive by a step). The pivot ties the root node's
position to the ground. casmbs uses corotational beams in (x, y, theta) with rotary inertia: two
discretisations of the same continuum.

Run: ``PYTHONPATH=$PWD python scripts/exudyn_boom.py`` prints the maximum measure at three designs
(casmbs and Exudyn, n_sub = 2 and 4).
"""
from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from exudyn_setup import generalized_alpha, quiet_settings

LENGTH, R_CYL, G = 2.0, 1.0, np.array([0.7, -0.5])
ALPHA_END, T_EXT = math.radians(25.0), 0.6
E, RHO, B, WALL = 210e9, 7850.0, 0.04, 0.002
PAYLOAD, GRAVITY = 20.0, 9.81
#: relative tolerances grow with the mesh as in scripts/exudyn_four_bar.py (ANCF axial stiffness ~ n_sub^2)
NEWTON_TOL = {"static_rel": 1e-8, "static_abs": 1e-10, "dyn_rel": 1e-8, "dyn_abs": 1e-10}


def lengths():
    L0 = float(np.hypot(*(np.array([R_CYL, 0.0]) - G)))
    L1 = float(np.hypot(*(R_CYL * np.array([math.cos(ALPHA_END), math.sin(ALPHA_END)]) - G)))
    return L0, L1


def cylinder_length(t: float):
    """(L, dL/dt) at t [s]."""
    L0, L1 = lengths()
    u = t / T_EXT
    if u >= 1:
        return L1, 0.0
    return L0 + (L1 - L0) * (u - math.sin(2 * math.pi * u) / (2 * math.pi)), \
        (L1 - L0) * (1 - math.cos(2 * math.pi * u)) / T_EXT


def rigid_angle(L: float) -> float:
    rho = float(np.hypot(*G))
    c = (R_CYL ** 2 + rho ** 2 - L ** 2) / (2 * R_CYL)
    return math.atan2(G[1], G[0]) + math.acos(c / rho)


def box(h):
    A = B * h - (B - 2 * WALL) * (h - 2 * WALL)
    return A, (B * h ** 3 - (B - 2 * WALL) * (h - 2 * WALL) ** 3) / 12.0


def simulate_exudyn(design_m, n_sub=2, h=2e-3, t_end=1.0, rho_inf=0.5, output_dt=0.01):
    """The boom in Exudyn: dict with ``t``, ``instants``, ``measure`` (m), ``tip`` (N x 2, m),
    ``cylinder_error_max`` (m, |p_C - G| - L(t) at the samples), ``n_coordinates``."""
    try:
        import exudyn as exu
        from exudyn.itemInterface import (
            LoadForceVector, LoadMassProportional, MarkerBodyMass, MarkerNodeCoordinate, MarkerNodeCoordinates,
            MarkerNodePosition, NodePoint2DSlope1, NodePointGround, ObjectANCFCable2D,
            ObjectConnectorCoordinate, ObjectConnectorCoordinateVector, ObjectMassPoint2D, SensorNode)
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise ImportError("simulate_exudyn needs the optional benchmark dependency 'exudyn'") from exc

    h1, h2 = (float(x) for x in design_m)
    n_el, n_steps = 2 * n_sub, int(round(t_end / h))
    tol_scale = max(1.0, (n_sub / 2.0) ** 2)
    workdir = tempfile.TemporaryDirectory(prefix="exudyn_boom_")
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        state = {"static": True}
        ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        m_ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
        m_ground_all = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=ground))
        nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[LENGTH * k / n_el, 0.0, 1.0, 0.0]))
                 for k in range(n_el + 1)]
        bodies = []
        for k in range(n_el):
            A, I = box(h1 if k < n_sub else h2)
            bodies.append(mbs.AddObject(ObjectANCFCable2D(
                nodeNumbers=[nodes[k], nodes[k + 1]], length=LENGTH / n_el, massPerLength=RHO * A,
                bendingStiffness=E * I, axialStiffness=E * A, useReducedOrderIntegration=0)))
        for i in (0, 1):
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[
                m_ground, mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=i))]))
        c_node = nodes[int(round(R_CYL / LENGTH * n_el))]

        def length_at(t):
            return cylinder_length(0.0 if state["static"] else t)[0]

        def uf_constraint(mbs_, t, itemNumber, q, q_t, velocityLevel):
            L = length_at(t)
            dx, dy = q[0] - G[0], q[1] - G[1]
            return [(dx * dx + dy * dy - L * L) / (2 * L)]

        def uf_jacobian(mbs_, t, itemNumber, q, q_t, velocityLevel):
            L = length_at(t)
            return np.array([[(q[0] - G[0]) / L, (q[1] - G[1]) / L, 0.0, 0.0]])

        mbs.AddObject(ObjectConnectorCoordinateVector(
            markerNumbers=[m_ground_all, mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=c_node))],
            scalingMarker0=np.zeros((1, 4)), constraintUserFunction=uf_constraint, jacobianUserFunction=uf_jacobian))
        tip = nodes[-1]
        mbs.AddObject(ObjectMassPoint2D(nodeNumber=tip, mass=PAYLOAD))
        mbs.AddLoad(LoadForceVector(markerNumber=mbs.AddMarker(MarkerNodePosition(nodeNumber=tip)),
                                    loadVector=[0.0, -GRAVITY * PAYLOAD, 0.0]))
        for b in bodies:
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                             loadVector=[0.0, -GRAVITY, 0.0]))
        sensors = [mbs.AddSensor(SensorNode(nodeNumber=n, storeInternal=True, writeToFile=False,
                                            outputVariableType=exu.OutputVariableType.Position))
                   for n in (tip, c_node)]
        mbs.Assemble()

        def settings():
            return quiet_settings(exu, workdir.name, h)

        exu.config.printToConsole = False
        ss = settings()
        ss.solution.sensors.active = False
        ss.staticSolver.newton.relativeTolerance = NEWTON_TOL["static_rel"] * tol_scale
        ss.staticSolver.newton.absoluteTolerance = NEWTON_TOL["static_abs"]
        if not mbs.SolveStatic(ss, updateInitialValues=True):
            raise RuntimeError("Exudyn static equilibrium failed")
        n_ode2 = mbs.systemData.ODE2Size()
        mbs.systemData.SetODE2Coordinates_t(coordinates=np.zeros(n_ode2), configuration=exu.ConfigurationType.Initial)
        ss = settings()
        generalized_alpha(ss, h, n_steps, rho_inf, NEWTON_TOL["dyn_rel"] * tol_scale, NEWTON_TOL["dyn_abs"])
        state["static"] = False
        if not mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha):
            raise RuntimeError("Exudyn generalized-alpha run failed")
        data = [np.array(mbs.GetSensorStoredData(s)) for s in sensors]
    finally:
        exu.config.printToConsole = True
        workdir.cleanup()
    t = data[0][:, 0]
    if len(t) != n_steps + 1:
        raise RuntimeError(f"unexpected sensor time grid ({len(t)} samples)")
    L = np.array([cylinder_length(tt)[0] for tt in t])
    cyl_err = np.abs(np.hypot(data[1][:, 1] - G[0], data[1][:, 2] - G[1]) - L).max()
    alpha = np.array([rigid_angle(x) for x in L])
    rigid_tip = LENGTH * np.stack([np.cos(alpha), np.sin(alpha)], 1)
    dev = data[0][:, 1:3] - rigid_tip
    m = np.hypot(dev[:, 0], dev[:, 1])
    n_out = int(round(t_end / output_dt))
    instants = np.round(np.arange(n_out + 1) * output_dt, 10)
    idx = [int(np.argmin(np.abs(t - x))) for x in instants]
    return {"t": t, "instants": instants, "measure": m[idx], "tip": data[0][:, 1:3], "dev": dev,
            "cylinder_error_max": float(cyl_err), "n_coordinates": n_ode2}


def casmbs_run(design_m, n_sub=2, **sets):
    """casmbs on problems/luffing_boom.py: dict with ``instants``, ``measure`` (m), ``max``, ``t_max``."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import constraint_values, simulator_for

    problem = load_problem_module(str(root / "problems" / "luffing_boom.py")).build(n_sub=n_sub, **sets)
    traj = simulator_for(problem, "tip").run(np.asarray(design_m, float))
    inst, vals = constraint_values(problem, "tip", traj)
    j = int(np.argmax(vals))
    return {"instants": np.asarray(inst), "measure": np.asarray(vals), "max": float(vals[j]), "t_max": float(inst[j])}


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--optimum", default="", help="a third design in mm, 'h1,h2'")
    ap.add_argument("--n-sub", default="2,4", help="meshes to compare (elements per design element)")
    args = ap.parse_args(argv)
    designs = {"start 80 mm": [0.08, 0.08], "60/40 mm": [0.06, 0.04]}
    if args.optimum:
        designs["optimum"] = [float(x) * 1e-3 for x in args.optimum.split(",")]
    print(f"{'design':<12} {'n_sub':>5} {'casmbs max [mm]':>16} {'at t [s]':>8} {'Exudyn max [mm]':>16} "
          f"{'at t [s]':>8} {'rel diff':>9}")
    worst = 0.0
    for name, d in designs.items():
        for ns in (int(x) for x in args.n_sub.split(",")):
            c = casmbs_run(d, n_sub=ns)
            r = simulate_exudyn(d, n_sub=ns)
            j = int(np.argmax(r["measure"]))
            e = float(r["measure"][j])
            rel = (c["max"] - e) / e
            worst = max(worst, abs(rel))
            print(f"{name:<12} {ns:>5} {c['max'] * 1e3:16.5f} {c['t_max']:8.3f} {e * 1e3:16.5f} "
                  f"{float(r['instants'][j]):8.3f} {100 * rel:8.3f}%", flush=True)
    print(f"largest relative difference {100 * worst:.3f} % (target 1 %)")
    return 0 if worst <= 0.01 else 1


if __name__ == "__main__":
    sys.exit(main())
