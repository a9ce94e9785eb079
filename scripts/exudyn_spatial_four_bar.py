"""Independent check of problems/spatial_four_bar.py: the same spatial four-bar in Exudyn, and a comparison.

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6). The module imports
without exudyn; only :func:`simulate_exudyn` needs it. Nothing here imports casmbs except
:func:`casmbs_histories` (the comparison in ``main``).

Model (SI units), the specification of problems/spatial_four_bar.py (TACS's ``examples/four_bar``) written
again from scratch
---------------------------------------------------------------------------------------------------------
* A = (0, 0, 0), B = (0, 0.12, 0), C = (0.24, 0.12, 0), D = (0.24, 0, 0); crank AB, coupler BC, follower CD;
  ``n_el`` elements on AB and CD, ``2 n_el`` on BC;
* solid square steel bars, side w (16, 16, 8 mm), E = 207e9, nu = 0.3, rho = 7800: EA, kappa G A (Cowper's
  rectangle, kappa = 10 (1 + nu) / (12 + 11 nu)) in both directions, G J with the St-Venant
  J = 0.1406 w^4 (the series of Timoshenko and Goodier), E I = E w^4 / 12, rotary inertia
  rho (2 I, I, I), rho A;
* revolute joints (``ObjectJointGeneric`` on ``MarkerNodeRigid``, rotation about the joint frame's z free)
  at B and D about z, at C about (sin 5 deg, 0, cos 5 deg); at A the crank's node is clamped to the ground
  with the rotation offset phi(t) about z (``offsetUserFunction``), phi the smooth run-up to
  omega = -0.6 rad/s over 1 s;
* gravity 9.81 along -z on the elements' mass; static equilibrium at t = 0, then generalized-alpha
  (index 3), h = 0.01, rho_inf = 0.5;
* output: the coupler midpoint's position minus its rigid (parallelogram) position
  B(t) + (0.12, 0, 0), B(t) = 0.12 (-sin phi, cos phi, 0).

Element: ``ObjectBeamGeometricallyExact`` (Simo-Reissner, linear interpolation of position and rotation
vector, one integration point, on ``NodeRigidBodyEP``: Euler parameters) against casmbs's corotational
cubic-Hermite beam: two different discretisations of the same continuum, compared at matched and at finer
meshes.

Run: ``PYTHONPATH=$PWD python scripts/exudyn_spatial_four_bar.py [--t-end 12 --adaptive] [--n-el 2] [--exudyn-n-el 4,8]``
prints the deviation histories' maxima and their difference relative to the maximum.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exudyn_setup import generalized_alpha, quiet_settings

L_CRANK, L_COUPLER = 0.12, 0.24
E, NU, RHO = 207e9, 0.3, 7800.0
WIDTHS = (0.016, 0.016, 0.008)
TILT_DEG, OMEGA, RUN_UP, GRAVITY = 5.0, -0.6, 1.0, 9.81
NEWTON_TOL = {"rel": 1e-7, "abs": 1e-6}     # N: the residual stalls near 1e-8 N (EA = 1.3e7 N)


def crank_angle(t: float) -> float:
    """phi(t) (rad): omega (t^2 / (2 T) + T / (4 pi^2) (cos(2 pi t / T) - 1)) for t < T, omega (t - T/2) after."""
    T = RUN_UP
    if t < T:
        return OMEGA * (t * t / (2 * T) + T / (4 * math.pi ** 2) * (math.cos(2 * math.pi * t / T) - 1))
    return OMEGA * (t - T / 2)


def crank_rate(t: float) -> float:
    T = RUN_UP
    return OMEGA / T * (t - T * math.sin(2 * math.pi * t / T) / (2 * math.pi)) if t < T else OMEGA


def rigid_midpoint(t: float) -> np.ndarray:
    phi = crank_angle(t)
    return np.array([-L_CRANK * math.sin(phi) + L_COUPLER / 2, L_CRANK * math.cos(phi), 0.0])


def torsion_constant_square(w: float, terms: int = 40) -> float:
    """St-Venant J of a square of side w: w^4 / 3 (1 - 192 / pi^5 sum_{n odd} tanh(n pi / 2) / n^5)."""
    s = sum(math.tanh(n * math.pi / 2) / n ** 5 for n in range(1, 2 * terms, 2))
    return w ** 4 / 3 * (1 - 192 / math.pi ** 5 * s)


def frame(e) -> np.ndarray:
    e = np.asarray(e, float) / np.linalg.norm(e)
    return np.column_stack([e, np.cross([0.0, 0.0, 1.0], e), [0.0, 0.0, 1.0]])


def simulate_exudyn(n_el: int = 2, h: float = 0.01, t_end: float = 12.0, rho_inf: float = 0.5,
                    widths=WIDTHS, tilt_deg: float = TILT_DEG, adaptive: bool = False) -> dict:
    """Simulate; returns ``t`` (N+1,), ``dev`` (N+1, 3): the coupler midpoint minus its rigid position (m),
    ``wall_time_s``, ``n_coordinates``. ``adaptive``: Exudyn's step reduction where Newton fails (at the
    change point, t = 3.12 s, for n_el >= 4 at h = 0.01 s), the output interpolated on the grid of h."""
    try:
        import exudyn as exu
        from exudyn.itemInterface import (
            NodeRigidBodyEP, ObjectBeamGeometricallyExact, ObjectJointGeneric, MarkerNodeRigid,
            MarkerBodyMass, LoadMassProportional, SensorNode, ObjectGround, MarkerBodyRigid)
        from exudyn.rigidBodyUtilities import RotationMatrix2EulerParameters
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise ImportError("simulate_exudyn needs the optional benchmark dependency 'exudyn'") from exc

    n_steps = int(round(t_end / h))
    G = E / (2 * (1 + NU))
    kappa = 10 * (1 + NU) / (12 + 11 * NU)
    workdir = tempfile.TemporaryDirectory(prefix="exudyn_spatial_four_bar_")
    state = {"static": True}
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        P = {"A": np.zeros(3), "B": np.array([0.0, L_CRANK, 0.0]), "C": np.array([L_COUPLER, L_CRANK, 0.0]),
             "D": np.array([L_COUPLER, 0.0, 0.0])}

        def section(w):
            A, I, J = w * w, w ** 4 / 12, torsion_constant_square(w)
            s = exu.BeamSection()
            s.stiffnessMatrix = np.diag([E * A, kappa * G * A, kappa * G * A, G * J, E * I, E * I])
            s.inertia = np.diag([RHO * 2 * I, RHO * I, RHO * I])
            s.massPerLength = RHO * A
            return s

        links, beams = [], []
        for (s, e), n, w in zip((("A", "B"), ("B", "C"), ("C", "D")), (n_el, 2 * n_el, n_el), widths):
            R = frame(P[e] - P[s])
            ep = list(RotationMatrix2EulerParameters(R))
            nodes = [mbs.AddNode(NodeRigidBodyEP(referenceCoordinates=list(P[s] + (P[e] - P[s]) * i / n) + ep))
                     for i in range(n + 1)]
            sec = section(w)
            L_el = float(np.linalg.norm(P[e] - P[s])) / n
            for i in range(n):
                beams.append(mbs.AddObject(ObjectBeamGeometricallyExact(nodeNumbers=[nodes[i], nodes[i + 1]],
                                                                        length=L_el, sectionData=sec)))
            links.append((nodes, R))
        (crank, Rab), (coupler, Rbc), (follower, Rcd) = links
        oGround = mbs.AddObject(ObjectGround())
        mGround = {}

        def frame_of(axis) -> np.ndarray:
            """Joint frame (global) with z along ``axis``."""
            z = np.asarray(axis, float) / np.linalg.norm(axis)
            x = np.cross([0.0, 1.0, 0.0], z)
            x /= np.linalg.norm(x)
            return np.column_stack([x, np.cross(z, x), z])

        def ground_marker(pos, Jf):
            return mbs.AddMarker(MarkerBodyRigid(bodyNumber=oGround, localHT=exu.HT(rotation=Jf, translation=list(pos))))

        def node_marker(node, R, Jf):
            """The joint frame expressed in the node's reference frame R."""
            return mbs.AddMarker(MarkerNodeRigid(nodeNumber=node, localHT=exu.HT(rotation=R.T @ Jf)))

        def revolute(m0, m1, free=True, offset=None):
            """Rotation about the joint frame's z free (``free``), or prescribed by ``offset`` (value, rate)."""
            kw = {} if offset is None else {"offsetUserFunction": offset[0], "offsetUserFunction_t": offset[1]}
            return mbs.AddObject(ObjectJointGeneric(markerNumbers=[m0, m1], constrainedAxes=[1, 1, 1, 1, 1, 0 if free else 1],
                                                    **kw))

        def phi_of(t):
            return 0.0 if state["static"] else crank_angle(t)

        def rate_of(t):
            return 0.0 if state["static"] else crank_rate(t)

        def uf_offset(mbs_, t, itemNumber, par):
            return [0.0, 0.0, 0.0, 0.0, 0.0, phi_of(t)]

        def uf_offset_t(mbs_, t, itemNumber, par):
            return [0.0, 0.0, 0.0, 0.0, 0.0, rate_of(t)]

        z, th = (0.0, 0.0, 1.0), math.radians(tilt_deg)
        Jz, Jc = frame_of(z), frame_of((math.sin(th), 0.0, math.cos(th)))
        revolute(ground_marker(P["A"], Jz), node_marker(crank[0], Rab, Jz), free=False, offset=(uf_offset, uf_offset_t))
        revolute(node_marker(crank[-1], Rab, Jz), node_marker(coupler[0], Rbc, Jz))
        revolute(node_marker(coupler[-1], Rbc, Jc), node_marker(follower[0], Rcd, Jc))
        revolute(ground_marker(P["D"], Jz), node_marker(follower[-1], Rcd, Jz))
        for b in beams:
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                             loadVector=[0.0, 0.0, -GRAVITY]))
        sensor = mbs.AddSensor(SensorNode(nodeNumber=coupler[n_el], storeInternal=True, writeToFile=False,
                                          outputVariableType=exu.OutputVariableType.Position))
        mbs.Assemble()

        def settings():
            return quiet_settings(exu, workdir.name, h)

        exu.config.printToConsole = False
        ss = settings()
        ss.solution.sensors.writePeriod = 1.0
        ss.staticSolver.newton.relativeTolerance = NEWTON_TOL["rel"]
        ss.staticSolver.newton.absoluteTolerance = NEWTON_TOL["abs"]
        if not mbs.SolveStatic(ss, updateInitialValues=True):
            raise RuntimeError("Exudyn static equilibrium failed")
        n_ode2 = mbs.systemData.ODE2Size()
        mbs.systemData.SetODE2Coordinates_t(coordinates=np.zeros(n_ode2), configuration=exu.ConfigurationType.Initial)
        state["static"] = False
        ss = settings()
        ti = generalized_alpha(ss, h, n_steps, rho_inf, NEWTON_TOL["rel"], NEWTON_TOL["abs"], adaptive=adaptive)
        ti.minimumStepSize = h / 1024
        ti.newton.maxIterations = 50
        t0 = time.perf_counter()
        if not mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha):
            raise RuntimeError("Exudyn generalized-alpha run failed")
        wall = time.perf_counter() - t0
        data = np.array(mbs.GetSensorStoredData(sensor))
    finally:
        exu.config.printToConsole = True
        workdir.cleanup()
    t = data[:, 0]
    if adaptive:
        grid = np.linspace(0.0, n_steps * h, n_steps + 1)
        data = np.column_stack([grid] + [np.interp(grid, t, data[:, k]) for k in (1, 2, 3)])
        t = grid
    if len(t) != n_steps + 1:
        raise RuntimeError(f"unexpected sensor time grid ({len(t)} samples, expected {n_steps + 1})")
    dev = data[:, 1:4] - np.array([rigid_midpoint(tt) for tt in t])
    return {"t": t, "dev": dev, "wall_time_s": wall, "n_coordinates": n_ode2}


def casmbs_histories(n_el: int = 2, h: float = 0.01, t_end: float = 12.0) -> dict:
    """``t``, ``dev`` (N+1, 3): casmbs's coupler midpoint deviation (problems/spatial_four_bar.py)."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import output_histories, simulator_for

    problem = load_problem_module(str(root / "problems" / "spatial_four_bar.py")).build(n_el=n_el, h=h, t_end=t_end)
    t0 = time.perf_counter()
    traj = simulator_for(problem, "midpoint").run(problem.design0)
    wall = time.perf_counter() - t0
    out = output_histories(problem, traj)
    return {"t": traj.t, "dev": np.column_stack([out[f"d{c}_mid"] for c in "xyz"]), "wall_time_s": wall}


def relative_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per component, max |a - b| over time divided by max |b| (b the reference)."""
    return np.abs(a - b).max(axis=0) / np.abs(b).max(axis=0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=2.5, help="s (the design horizon; TACS: 12)")
    ap.add_argument("--h", type=float, default=0.01)
    ap.add_argument("--n-el", type=int, default=2, help="casmbs's mesh (elements on the crank)")
    ap.add_argument("--exudyn-n-el", default="4,8", help="Exudyn's meshes")
    ap.add_argument("--adaptive", action="store_true", help="Exudyn's step reduction (needed through the change "
                                                              "point, t = 3.12 s, at n_el >= 4)")
    ap.add_argument("--save", default="", help="an .npz file for the histories")
    args = ap.parse_args(argv)
    c = casmbs_histories(args.n_el, args.h, args.t_end)
    print(f"casmbs n_el = {args.n_el}: max |dev| x, y, z = {np.abs(c['dev']).max(0) * 1e3} mm "
          f"({c['wall_time_s']:.1f} s)", flush=True)
    saved = {"t": c["t"], "casmbs": c["dev"]}
    for n in [int(x) for x in args.exudyn_n_el.split(",")]:
        r = simulate_exudyn(n, args.h, args.t_end, adaptive=args.adaptive)
        rel = relative_difference(c["dev"], r["dev"])
        norm = np.abs(np.linalg.norm(c["dev"], axis=1) - np.linalg.norm(r["dev"], axis=1)).max()
        print(f"Exudyn n_el = {n}: max |dev| x, y, z = {np.abs(r['dev']).max(0) * 1e3} mm ({r['wall_time_s']:.1f} s); "
              f"max |casmbs - Exudyn| / max |Exudyn| per component {rel}, of |dev| "
              f"{norm / np.linalg.norm(r['dev'], axis=1).max():.3g}", flush=True)
        saved[f"exudyn_{n}"] = r["dev"]
    if args.save:
        np.savez(args.save, **saved)
    return 0


if __name__ == "__main__":
    sys.exit(main())
