"""Independent check of problems/spin_up_beam.py: the spin-up beam in Exudyn, and a comparison.

Optional benchmark dependency ``exudyn`` (tested with 1.13.6). Model written again from the
specification: a beam of L = 10 m, EA = 2.8e7 N, EI = 1.4e4 N m^2, rho A = 1.2 kg/m,
``ObjectANCFCable2D`` elements (Euler-Bernoulli, no rotary inertia), the root node pinned
at the origin and its slope direction prescribed as the hub angle theta(t) (spin-up to
omega_s = 4 rad/s in T_s = 15 s), no gravity, at rest and undeformed at t = 0,
generalized-alpha (index 3, rho_inf = 0.5), fixed step h.

Output: the tip position in the hub frame, u (axial) and v (transverse).

Run: ``PYTHONPATH=$PWD python scripts/exudyn_spin_up.py`` prints v_tip at selected times for
casmbs and Exudyn, the largest |v_tip| of each, the largest history difference, and the
steady centrifugal stretch against its closed form rho A omega^2 L^3 / (3 EA).
"""
from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exudyn_setup import generalized_alpha, quiet_settings

L, EA, EI, RHOA = 10.0, 2.8e7, 1.4e4, 1.2
OMEGA_S, T_S = 4.0, 15.0


def hub_angle(t: float) -> float:
    if t < T_S:
        return OMEGA_S / T_S * (t * t / 2 + (T_S / (2 * math.pi)) ** 2 * (math.cos(2 * math.pi * t / T_S) - 1))
    return OMEGA_S * (t - T_S / 2)


def simulate_exudyn(n_el=8, h=0.01, t_end=30.0, rho_inf=0.5):
    """Returns dict ``t`` (N), ``u_tip``, ``v_tip`` (N, m, hub frame), ``wall_time_s``."""
    import exudyn as exu
    from exudyn.itemInterface import (NodePoint2DSlope1, NodePointGround, ObjectANCFCable2D, MarkerNodeCoordinate,
                                      MarkerNodeCoordinates, ObjectConnectorCoordinate,
                                      ObjectConnectorCoordinateVector, SensorNode)

    n_steps = int(round(t_end / h))
    workdir = tempfile.TemporaryDirectory(prefix="exudyn_spin_up_")
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        mg = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
        mgall = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=ground))
        nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[L * k / n_el, 0.0, 1.0, 0.0]))
                 for k in range(n_el + 1)]
        for k in range(n_el):
            mbs.AddObject(ObjectANCFCable2D(nodeNumbers=[nodes[k], nodes[k + 1]], length=L / n_el, massPerLength=RHOA,
                                            bendingStiffness=EI, axialStiffness=EA, useReducedOrderIntegration=0))
        for i in (0, 1):
            mbs.AddObject(ObjectConnectorCoordinate(
                markerNumbers=[mg, mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=i))]))

        def uf_c(mbs_, t, itemNumber, q, q_t, velocityLevel):
            th = hub_angle(t)
            return [-math.sin(th) * q[2] + math.cos(th) * q[3]]

        def uf_j(mbs_, t, itemNumber, q, q_t, velocityLevel):
            th = hub_angle(t)
            return np.array([[0.0, 0.0, -math.sin(th), math.cos(th)]])

        mbs.AddObject(ObjectConnectorCoordinateVector(
            markerNumbers=[mgall, mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=nodes[0]))],
            scalingMarker0=np.zeros((1, 4)), constraintUserFunction=uf_c, jacobianUserFunction=uf_j))
        sensor = mbs.AddSensor(SensorNode(nodeNumber=nodes[-1], storeInternal=True, writeToFile=False,
                                          outputVariableType=exu.OutputVariableType.Position))
        mbs.Assemble()
        ss = quiet_settings(exu, workdir.name, h)
        # the first steps start from rest with residuals near zero, where the relative test
        # cannot converge; 1e-7 N absolute against inertial loads of ~6 N (full Newton gives
        # the same tip history to 1e-10 m)
        generalized_alpha(ss, h, n_steps, rho_inf, 1e-8, 1e-7)
        exu.config.printToConsole = False
        t0 = time.perf_counter()
        if not mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha):
            raise RuntimeError("Exudyn generalized-alpha run failed")
        wall = time.perf_counter() - t0
        data = np.array(mbs.GetSensorStoredData(sensor))
    finally:
        exu.config.printToConsole = True
        workdir.cleanup()
    t = data[:, 0]
    th = np.array([hub_angle(x) for x in t])
    x, y = data[:, 1], data[:, 2]
    return {"t": t, "u_tip": np.cos(th) * x + np.sin(th) * y - L, "v_tip": -np.sin(th) * x + np.cos(th) * y,
            "wall_time_s": wall}


def casmbs_history(n_sub=2, h=0.01, t_end=30.0):
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import output_histories, simulator_for

    problem = load_problem_module(str(root / "problems" / "spin_up_beam.py")).build(n_sub=n_sub, h=h, t_end=t_end)
    traj = simulator_for(problem, "tip").run(problem.design0)
    hist = output_histories(problem, traj)
    return {"t": traj.t, "u_tip": hist["u_tip"], "v_tip": hist["v_tip"], "wall_time_s": traj.stats["wall_time_s"]}


def main() -> int:
    c = casmbs_history()
    e = simulate_exudyn(n_el=8)
    if len(c["t"]) != len(e["t"]) or np.abs(c["t"] - e["t"]).max() > 1e-9:
        raise RuntimeError("time grids differ")
    print(f"{'t [s]':>6} {'casmbs v_tip [m]':>17} {'Exudyn v_tip [m]':>17}")
    for tt in (2.5, 5.0, 7.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0):
        k = int(np.argmin(np.abs(c["t"] - tt)))
        print(f"{tt:6.1f} {c['v_tip'][k]:17.5f} {e['v_tip'][k]:17.5f}")
    mc, me = np.abs(c["v_tip"]).max(), np.abs(e["v_tip"]).max()
    diff = np.abs(c["v_tip"] - e["v_tip"]).max()
    print(f"max |v_tip|: casmbs {mc:.5f} m at t = {c['t'][np.argmax(np.abs(c['v_tip']))]:.2f} s, "
          f"Exudyn {me:.5f} m at t = {e['t'][np.argmax(np.abs(e['v_tip']))]:.2f} s, rel diff {100 * (mc - me) / me:.3f} %")
    print(f"largest |v_tip(casmbs) - v_tip(Exudyn)| over 0..30 s: {1e3 * diff:.3f} mm")
    late = c["t"] > 20
    u_cf = RHOA * OMEGA_S ** 2 * L ** 3 / (3 * EA)
    print(f"steady stretch u_tip (t > 20 s): casmbs {1e3 * c['u_tip'][late].mean():.5f} mm, "
          f"Exudyn {1e3 * e['u_tip'][late].mean():.5f} mm, linear closed form {1e3 * u_cf:.5f} mm")
    print(f"wall time: casmbs {c['wall_time_s']:.2f} s, Exudyn {e['wall_time_s']:.2f} s")
    return 0 if abs(mc - me) / me <= 0.01 and diff <= 0.005 else 1


if __name__ == "__main__":
    sys.exit(main())
