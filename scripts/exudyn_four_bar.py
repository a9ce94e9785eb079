"""Independent check of problems/four_bar.py: the same flexible four-bar in Exudyn, and a comparison.

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6).
The module imports without exudyn; only :func:`simulate_exudyn` needs it. Nothing here
imports casmbs except :func:`casmbs_max` (the comparison in ``main``).

Model (SI units), the specification of problems/four_bar.py written again from scratch
---------------------------------------------------------------------------------------
* ground pivots A = (0, 0), D = (0.8, 0); crank AB 0.2 m along +y at t = 0, solid steel
  circle of 40 mm (E 210e9, rho 7850), ``n_sub`` elements, clamped to the drive at A;
* coupler BC 0.8 m and rocker DC 0.5 m, aluminium tubes (E 72e9, rho 2700, inner
  diameter 0.8 d), two design elements each (d1, d2 from B; d3, d4 from D), each
  ``n_sub`` elements; C on the upper assembly branch; revolute joints at B and C
  (separate nodes whose displacements are tied), rocker pinned at D;
* 0.5 kg point mass at the coupler midpoint, gravity 9.81 along -y;
* crank angle phi(t) prescribed at A (pi/2 + smooth spin-up to 40 rad/s at T = 0.25 s);
* static equilibrium at t = 0, then generalized-alpha, h = 5e-4, rho_inf = 0.5, to 0.6 s;
* measure sqrt(|dev(coupler mid)|^2 + |dev(rocker mid)|^2), dev = flexible minus rigid
  position, at t = 0, 0.005, ..., 0.6 s.

Element: ``ObjectANCFCable2D`` (Euler-Bernoulli, cubic Hermite ANCF with nodal position
and slope, geometrically nonlinear, consistent mass, no rotary inertia, no shear), as in
scripts/exudyn_robot.py; the prescribed crank rotation is the constraint
-sin(phi) x' + cos(phi) y' = 0 on the slope of the node at A. casmbs uses corotational
Euler-Bernoulli beams in absolute nodal coordinates (x, y, theta) with rotary inertia: two
different discretisations of the same continuum, which converge to the same answer.

Run: ``PYTHONPATH=$PWD python scripts/exudyn_four_bar.py`` prints the table of the maximum
measure at three designs (casmbs n_sub = 2 and 4, Exudyn n_sub = 2 and 4).
"""
from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exudyn_setup import generalized_alpha, quiet_settings

L_GROUND, L_CRANK, L_COUPLER, L_ROCKER = 0.8, 0.2, 0.8, 0.5
E_AL, RHO_AL, INNER_RATIO = 72e9, 2700.0, 0.8
E_ST, RHO_ST, D_CRANK = 210e9, 7850.0, 0.04
M_COUPLER, GRAVITY = 0.5, 9.81
OMEGA, T_SPIN = 40.0, 0.25
NEWTON_TOL = {"static_rel": 1e-8, "static_abs": 1e-10, "dyn_rel": 1e-8, "dyn_abs": 1e-10}


def crank_angle(t: float) -> float:
    """phi(t) [rad]: pi/2 + omega (t^2/(2T) + T/(4 pi^2)(cos(2 pi t/T) - 1)) for t < T, then linear."""
    if t < T_SPIN:
        return math.pi / 2 + OMEGA * (t * t / (2 * T_SPIN)
                                      + T_SPIN / (4 * math.pi ** 2) * (math.cos(2 * math.pi * t / T_SPIN) - 1))
    return math.pi / 2 + OMEGA * (t - T_SPIN / 2)


def rigid_points(phi: float):
    """Rigid B, C (upper branch), coupler and rocker midpoints for crank angle phi [rad]."""
    B = L_CRANK * np.array([math.cos(phi), math.sin(phi)])
    D = np.array([L_GROUND, 0.0])
    # C: intersection of the circles |C - B| = l_BC and |C - D| = l_DC, the one left of B->D
    e = np.linalg.norm(D - B)
    u = (D - B) / e
    x = (L_COUPLER ** 2 - L_ROCKER ** 2 + e ** 2) / (2 * e)
    y = math.sqrt(L_COUPLER ** 2 - x ** 2)
    C = B + x * u + y * np.array([-u[1], u[0]])
    return B, C, (B + C) / 2, (D + C) / 2


def tube(d, inner_ratio):
    return math.pi / 4 * d * d * (1 - inner_ratio ** 2), math.pi / 64 * d ** 4 * (1 - inner_ratio ** 4)


def simulate_exudyn(design_m, n_sub=2, h=5e-4, t_end=0.6, rho_inf=0.5, output_dt=0.005):
    """Simulate the four-bar with Exudyn; returns dict with ``t``, ``instants``, ``measure`` (m, at the
    instants), ``dev_coupler`` / ``dev_rocker`` (N x 2, m), ``wall_time_s``, ``n_coordinates``."""
    try:
        import exudyn as exu
        from exudyn.itemInterface import (
            NodePoint2DSlope1, NodePointGround, ObjectANCFCable2D, ObjectMassPoint2D, MarkerNodeCoordinate,
            MarkerNodeCoordinates, MarkerBodyMass, MarkerNodePosition, ObjectConnectorCoordinate,
            ObjectConnectorCoordinateVector, LoadMassProportional, LoadForceVector, SensorNode)
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise ImportError("simulate_exudyn needs the optional benchmark dependency 'exudyn'") from exc

    design_m = [float(d) for d in design_m]
    if len(design_m) != 4:
        raise ValueError("design_m must hold 4 outer diameters in metres")
    n_steps = int(round(t_end / h))
    tol_scale = max(1.0, (n_sub / 2.0) ** 2)
    workdir = tempfile.TemporaryDirectory(prefix="exudyn_four_bar_")
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        state = {"static": True}
        nGround = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        mGround = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nGround, coordinate=0))
        mGroundAll = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=nGround))

        def member(P, Q, n_el, props):
            d = Q - P
            length = float(np.linalg.norm(d))
            c, s = d / length
            nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[*(P + d * k / n_el), c, s]))
                     for k in range(n_el + 1)]
            bodies = []
            for k in range(n_el):
                rhoA, EA, EI = props(k)
                bodies.append(mbs.AddObject(ObjectANCFCable2D(
                    nodeNumbers=[nodes[k], nodes[k + 1]], length=length / n_el, massPerLength=rhoA,
                    bendingStiffness=EI, axialStiffness=EA, useReducedOrderIntegration=0)))
            return nodes, bodies

        def alu(d):
            A, I = tube(d, INNER_RATIO)
            return RHO_AL * A, E_AL * A, E_AL * I

        A_c, I_c = tube(D_CRANK, 0.0)
        B0, C0, _, _ = rigid_points(math.pi / 2)
        A0, D0 = np.zeros(2), np.array([L_GROUND, 0.0])
        crank, bc = member(A0, B0, n_sub, lambda k: (RHO_ST * A_c, E_ST * A_c, E_ST * I_c))
        coupler, bco = member(B0, C0, 2 * n_sub, lambda k: alu(design_m[k // n_sub]))
        rocker, bro = member(D0, C0, 2 * n_sub, lambda k: alu(design_m[2 + k // n_sub]))

        def cm(node, i):
            return mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=i))

        for i in (0, 1):  # pivots A and D, joints B and C (equal reference positions)
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mGround, cm(crank[0], i)]))
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mGround, cm(rocker[0], i)]))
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[cm(crank[-1], i), cm(coupler[0], i)]))
            mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[cm(coupler[-1], i), cm(rocker[-1], i)]))

        def phi_at(t):
            return math.pi / 2 if state["static"] else crank_angle(t)

        def uf_constraint(mbs_, t, itemNumber, q, q_t, velocityLevel):
            phi = phi_at(t)
            return [-math.sin(phi) * q[2] + math.cos(phi) * q[3]]

        def uf_jacobian(mbs_, t, itemNumber, q, q_t, velocityLevel):
            phi = phi_at(t)
            return np.array([[0.0, 0.0, -math.sin(phi), math.cos(phi)]])

        mbs.AddObject(ObjectConnectorCoordinateVector(
            markerNumbers=[mGroundAll, mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=crank[0]))],
            scalingMarker0=np.zeros((1, 4)), constraintUserFunction=uf_constraint, jacobianUserFunction=uf_jacobian))

        mid_c, mid_r = coupler[n_sub], rocker[n_sub]
        mbs.AddObject(ObjectMassPoint2D(nodeNumber=mid_c, mass=M_COUPLER))
        mbs.AddLoad(LoadForceVector(markerNumber=mbs.AddMarker(MarkerNodePosition(nodeNumber=mid_c)),
                                    loadVector=[0.0, -GRAVITY * M_COUPLER, 0.0]))
        for b in bc + bco + bro:
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                             loadVector=[0.0, -GRAVITY, 0.0]))
        sensors = [mbs.AddSensor(SensorNode(nodeNumber=n, storeInternal=True, writeToFile=False,
                                            outputVariableType=exu.OutputVariableType.Position))
                   for n in (mid_c, mid_r)]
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
        t0 = time.perf_counter()
        if not mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha):
            raise RuntimeError("Exudyn generalized-alpha run failed")
        wall = time.perf_counter() - t0
        data = [np.array(mbs.GetSensorStoredData(s)) for s in sensors]
    finally:
        exu.config.printToConsole = True
        workdir.cleanup()

    t = data[0][:, 0]
    if len(t) != n_steps + 1:
        raise RuntimeError(f"unexpected sensor time grid ({len(t)} samples)")
    rig = [rigid_points(crank_angle(tt)) for tt in t]
    dev_c = data[0][:, 1:3] - np.array([r[2] for r in rig])
    dev_r = data[1][:, 1:3] - np.array([r[3] for r in rig])
    m = np.sqrt((dev_c ** 2).sum(1) + (dev_r ** 2).sum(1))
    n_out = int(round(t_end / output_dt))
    instants = np.round(np.arange(n_out + 1) * output_dt, 10)
    idx = [int(np.argmin(np.abs(t - ti_))) for ti_ in instants]
    return {"t": t, "instants": instants, "measure": m[idx], "dev_coupler": dev_c, "dev_rocker": dev_r,
            "wall_time_s": wall, "n_coordinates": n_ode2}


def casmbs_max(design_m, n_sub=2, **sets):
    """Max measure [m] and its time from casmbs (problems/four_bar.py, fast stepper)."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import constraint_values, simulator_for

    problem = load_problem_module(str(root / "problems" / "four_bar.py")).build(n_sub=n_sub, **sets)
    traj = simulator_for(problem, "midpoints").run(np.asarray(design_m, float))
    inst, vals = constraint_values(problem, "midpoints", traj)
    j = int(np.argmax(vals))
    return float(vals[j]), float(inst[j])


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--optimum", default="", help="a fourth design in mm, e.g. the nested optimum 'd1,d2,d3,d4'")
    ap.add_argument("--n-sub", default="2,4", help="meshes to compare (elements per design element)")
    args = ap.parse_args(argv)
    designs = {"start 40 mm": [0.04] * 4, "all 25 mm": [0.025] * 4}
    if args.optimum:
        designs["optimum"] = [float(x) * 1e-3 for x in args.optimum.split(",")]
    meshes = [int(x) for x in args.n_sub.split(",")]
    print(f"{'design':<14} {'n_sub':>5} {'casmbs max [mm]':>16} {'at t [s]':>8} {'Exudyn max [mm]':>16} "
          f"{'at t [s]':>8} {'rel diff':>9}")
    worst = 0.0
    for name, d in designs.items():
        for ns in meshes:
            c, tc = casmbs_max(d, n_sub=ns)
            r = simulate_exudyn(d, n_sub=ns)
            j = int(np.argmax(r["measure"]))
            e, te = float(r["measure"][j]), float(r["instants"][j])
            rel = (c - e) / e
            worst = max(worst, abs(rel))
            print(f"{name:<14} {ns:>5} {c * 1e3:16.5f} {tc:8.3f} {e * 1e3:16.5f} {te:8.3f} {100 * rel:8.3f}%",
                  flush=True)
    print(f"largest relative difference {100 * worst:.3f} % (target 1 %)")
    return 0 if worst <= 0.01 else 1


if __name__ == "__main__":
    sys.exit(main())
