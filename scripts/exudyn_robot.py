"""Independent reference simulation of the flexible 2-link planar robot in Exudyn.

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6).
The module imports without exudyn; only :func:`simulate_exudyn` needs it.

Model (SI units)
----------------
* two links of 0.6 m, each made of 2 design elements of 0.3 m (diameters
  d1, d2 on link 1 from the base, d3, d4 on link 2 from the elbow); each design
  element is split into ``n_sub`` finite elements;
* aluminium tube E = 72e9, rho = 2700, inner diameter = 0.8 * outer diameter;
* point masses 2 kg at hinge A and 1 kg at the tip, gravity 9.81 along -y;
* link 1 root pinned at the origin with absolute cross-section rotation
  prescribed = phi1(t); link 2 root is a separate node pinned to link 1's end
  node, its absolute rotation prescribed = phi2(t); phi1, phi2 follow from the
  rigid inverse kinematics of the ideal tip path;
* initial state: static equilibrium under gravity at t = 0, zero velocity;
* generalized-alpha (Exudyn, index 3), h = 5e-4, rho_inf = 0.5, t_end = 0.66.

Element: ``ObjectANCFCable2D`` (Euler-Bernoulli, cubic Hermite / ANCF with
nodal position and slope, geometrically nonlinear, consistent mass, no rotary
inertia, no shear). The cross-section rotation of an Euler-Bernoulli beam is
the direction of the centre-line slope r' = (x', y'); prescribing the absolute
rotation phi(t) at a node is therefore the single (linear in q, time-dependent
coefficients) constraint  -sin(phi) x' + cos(phi) y' = 0, implemented with
``ObjectConnectorCoordinateVector`` and a Python constraint / Jacobian user
function. The slope length (axial stretch) stays free.

As specified, link 2's root rotation is prescribed in the inertial frame, so the
elbow actuator reacts on the ground, not on link 1 (hinge A passes force only).

Static equilibrium: ``SolveStatic`` with the rotations frozen at their t = 0
values (the static solver's quasi-time would otherwise be fed to phi(t));
its result becomes the initial state (``updateInitialValues``), velocities zero.

Exudyn's generalized-alpha: Chung-Hulbert parameters from rho_inf
(alpha_m = (2 rho - 1)/(rho + 1), alpha_f = rho/(rho + 1)) in the Arnold-Bruels
form (equilibrium at t_{n+1}, algorithmic accelerations), Newton on the
accelerations, modified Newton (Jacobian reused), constraints at position level
(index 3, no velocity-level stabilisation), consistent initial accelerations.
Fixed step: adaptive step reduction is switched off.

Cross-check (``element="ge2d"``; ``python scripts/exudyn_robot.py`` prints both lines):
the same model with ``ObjectBeamGeometricallyExact2D`` (Exudyn's geometrically
exact planar beam: 2 nodes, linear interpolation, shear stiffness 10 EA, rotary
inertia; Exudyn 1.13.6 has no quadratic planar variant) converges to these
results at second order, max eq22 0.89157 / 0.95691 / 0.97756 / 0.98249 /
0.98370 mm for 2 / 4 / 8 / 16 / 32 elements per link against 0.98390 mm here
(design 1; the ANCF element is converged to 4e-6 at 2 elements per link).
"""

from __future__ import annotations

import math
import os
import tempfile
import time

import numpy as np

from exudyn_setup import generalized_alpha, quiet_settings

# ---------------------------------------------------------------------------
# problem data
L_LINK = 0.6
N_DESIGN_PER_LINK = 2
L_DESIGN = L_LINK / N_DESIGN_PER_LINK
E_MOD = 72e9
NU = 0.3  # not used by an Euler-Bernoulli element (no shear)
RHO = 2700.0
INNER_RATIO = 0.8
M_HINGE = 2.0
M_TIP = 1.0
GRAVITY = 9.81
THETA1_0 = math.radians(120.0)
THETA2_0 = math.radians(150.0)  # relative; link-2 absolute angle = theta1 - theta2
T_MOVE = 0.5
STROKE = 0.5
# Newton tolerances (Exudyn residual norms); relative ones are scaled with the mesh
NEWTON_TOL = {"static_rel": 1e-8, "static_abs": 1e-10, "dyn_rel": 1e-8, "dyn_abs": 1e-10}


def section(d):
    """Area and second moment of area of the hollow tube with outer diameter d."""
    di = INNER_RATIO * d
    area = math.pi / 4.0 * (d * d - di * di)
    inertia = math.pi / 64.0 * (d ** 4 - di ** 4)
    return area, inertia


def start_angles():
    """Absolute link angles at t = 0 (phi1, phi2)."""
    return THETA1_0, THETA1_0 - THETA2_0


def start_tip():
    phi1, phi2 = start_angles()
    return np.array([L_LINK * (math.cos(phi1) + math.cos(phi2)),
                     L_LINK * (math.sin(phi1) + math.sin(phi2))])


def path_offset(t, hold=False):
    """D(t) of the ideal tip path, Eq. (21) (scalar or array); held at D(T) for t > T when ``hold``."""
    t = np.asarray(t, dtype=float)
    t = np.minimum(t, T_MOVE) if hold else t
    return (STROKE / T_MOVE) * (t - T_MOVE / (2.0 * math.pi) * np.sin(2.0 * math.pi * t / T_MOVE))


def ideal_tip(t, hold=False):
    """Ideal tip position p(t); shape (2,) for scalar t, (N, 2) for arrays."""
    d = path_offset(t, hold)
    p0 = start_tip()
    return np.stack([p0[0] + d, p0[1] + d], axis=-1)


def rigid_ik(p):
    """Closed-form rigid 2-link IK keeping the start elbow branch.

    Returns absolute angles (phi1, phi2) of link 1 and link 2 for tip position p.
    The relative angle q2 = phi2 - phi1 is negative (-150 deg at t = 0).
    """
    px, py = float(p[0]), float(p[1])
    l1 = l2 = L_LINK
    c2 = (px * px + py * py - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    q2 = -math.acos(c2)
    phi1 = math.atan2(py, px) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    phi2 = phi1 + q2
    return phi1, phi2


def rigid_angles(t, hold=False):
    """(phi1(t), phi2(t)) of the rigid robot following the ideal tip path."""
    return rigid_ik(ideal_tip(float(t), hold))


# ---------------------------------------------------------------------------
ELEMENTS = ("ancf", "ge2d")
SHEAR_FACTOR_GE2D = 10.0   # shear stiffness of the GE2D element = 10 EA: nearly Euler-Bernoulli, like casmbs (100 EA: Newton stalls)


def simulate_exudyn(design_m, n_sub=2, h=5e-4, t_end=0.66, rho_inf=0.5, verbose=0, hold_after_T=False,
                    element="ancf"):
    """Simulate the flexible robot with Exudyn.

    Parameters
    ----------
    design_m : sequence of 4 outer diameters [m] (d1, d2 on link 1 from the
        base; d3, d4 on link 2 from the elbow).
    n_sub : beam finite elements per design element.
    element : "ancf" (``ObjectANCFCable2D``, default) or "ge2d"
        (``ObjectBeamGeometricallyExact2D`` on ``NodeRigidBody2D`` nodes: Exudyn's
        geometrically exact, shear-deformable 2-node planar beam, shear stiffness
        ``SHEAR_FACTOR_GE2D * EA``, rotary inertia rho I; the absolute rotation of a
        link root is its node's rotation coordinate, prescribed by a
        ``CoordinateConstraint`` whose offset follows phi(t)).
    h, t_end, rho_inf : generalized-alpha step size, end time, spectral radius.
    verbose : Exudyn solver verbosity (0 = quiet; for debugging only).
    hold_after_T : hold the tip at D(T) for t > T (default False: Eq. (21) on the whole
        horizon, the default of problems/robot_2dof.py).

    Returns
    -------
    dict with numpy arrays ``t`` (N), ``tip`` (N x 2), ``hinge_a`` (N x 2),
    ``eq22`` (values at t = 0, 0.01, ..., 0.66), ``eq23`` (t = 0, ..., 0.50),
    plus ``wall_time_s`` and ``cpu_time_s`` (dynamic solve only, wall and process time), ``build_time_s`` (model build,
    assembly and static equilibrium), ``static_time_s`` (static solve part of
    build), ``tip_static`` / ``hinge_a_static`` (static equilibrium positions)
    ``n_coordinates`` and ``rotation_error_max`` (largest deviation [rad] of
    the achieved root slope angles from the prescribed phi1, phi2).
    """
    try:
        import exudyn as exu
        from exudyn.itemInterface import (
            NodePoint2DSlope1, NodePointGround, ObjectANCFCable2D, ObjectMassPoint2D,
            NodeRigidBody2D, ObjectBeamGeometricallyExact2D,
            MarkerNodeCoordinate, MarkerNodeCoordinates, MarkerBodyMass, MarkerNodePosition,
            ObjectConnectorCoordinate, ObjectConnectorCoordinateVector,
            LoadMassProportional, LoadForceVector, SensorNode,
        )
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise ImportError(
            "simulate_exudyn needs the optional benchmark dependency 'exudyn' "
            "(install it with: pip install exudyn)") from exc

    if element not in ELEMENTS:
        raise ValueError(f"element: must be one of {ELEMENTS}, got {element!r}")
    ge2d = element == "ge2d"
    design_m = [float(d) for d in design_m]
    if len(design_m) != 2 * N_DESIGN_PER_LINK:
        raise ValueError("design_m must hold 4 outer diameters in metres")
    n_sub = int(n_sub)
    n_steps = int(round(t_end / h))
    # Exudyn's Newton test is residual based; the round-off floor of the residual
    # grows with the axial stiffness EA/le of short elements, so the relative
    # tolerance is loosened with the mesh (1e-8 up to n_sub = 2). Without this,
    # n_sub >= 8 hits the floor and Exudyn silently halves the step.
    tol_scale = max(1.0, (n_sub / 2.0) ** 2)
    if ge2d:   # its shear stiffness (10 EA) lifts the floor further: 1e-8 stalls from n_sub = 2 on
        tol_scale = 10.0 * max(1.0, n_sub ** 2 / 4.0) if n_sub > 1 else 1.0

    t_build0 = time.perf_counter()
    workdir = tempfile.TemporaryDirectory(prefix="exudyn_robot_")
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()

        phi1_0, phi2_0 = start_angles()
        # while 'static' is True the prescribed rotations are frozen at their t=0
        # values (the static solver runs in a quasi-time 0..1)
        state = {"static": True}

        def angles_at(t):
            return (phi1_0, phi2_0) if state["static"] else rigid_angles(t, hold_after_T)

        nGround = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        mGroundCoord = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nGround, coordinate=0))
        mGroundAll = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=nGround))

        n_el_link = N_DESIGN_PER_LINK * n_sub
        le = L_DESIGN / n_sub

        def build_link(origin, angle, diameters):
            c, s = math.cos(angle), math.sin(angle)
            nodes = []
            for k in range(n_el_link + 1):
                x = origin[0] + k * le * c
                y = origin[1] + k * le * s
                if ge2d:
                    nodes.append(mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[x, y, angle])))
                else:
                    nodes.append(mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[x, y, c, s])))
            bodies = []
            for k in range(n_el_link):
                d = diameters[k // n_sub]
                area, inertia = section(d)
                if ge2d:
                    b = mbs.AddObject(ObjectBeamGeometricallyExact2D(
                        nodeNumbers=[nodes[k], nodes[k + 1]], length=le, massPerLength=RHO * area,
                        crossSectionInertia=RHO * inertia, bendingStiffness=E_MOD * inertia,
                        axialStiffness=E_MOD * area, shearStiffness=SHEAR_FACTOR_GE2D * E_MOD * area))
                else:
                    b = mbs.AddObject(ObjectANCFCable2D(
                        nodeNumbers=[nodes[k], nodes[k + 1]], length=le,
                        massPerLength=RHO * area, bendingStiffness=E_MOD * inertia,
                        axialStiffness=E_MOD * area, useReducedOrderIntegration=0))
                bodies.append(b)
            return nodes, bodies

        pA0 = (L_LINK * math.cos(phi1_0), L_LINK * math.sin(phi1_0))
        nodes1, bodies1 = build_link((0.0, 0.0), phi1_0, design_m[0:2])
        nodes2, bodies2 = build_link(pA0, phi2_0, design_m[2:4])

        def coord_marker(node, i):
            return mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=i))

        # pin link-1 root to the ground (nodal displacements zero; reference at origin)
        for i in (0, 1):
            mbs.AddObject(ObjectConnectorCoordinate(
                markerNumbers=[mGroundCoord, coord_marker(nodes1[0], i)]))
        # hinge A: separate nodes sharing position (same reference -> equal displacements)
        for i in (0, 1):
            mbs.AddObject(ObjectConnectorCoordinate(
                markerNumbers=[coord_marker(nodes1[-1], i), coord_marker(nodes2[0], i)]))

        # prescribed absolute rotation = direction of the nodal slope vector
        def make_rotation_constraint(node, which):
            def uf_constraint(mbs_, t, itemNumber, q, q_t, velocityLevel):
                phi = angles_at(t)[which]
                return [-math.sin(phi) * q[2] + math.cos(phi) * q[3]]

            def uf_jacobian(mbs_, t, itemNumber, q, q_t, velocityLevel):
                phi = angles_at(t)[which]
                return np.array([[0.0, 0.0, -math.sin(phi), math.cos(phi)]])

            mNode = mbs.AddMarker(MarkerNodeCoordinates(nodeNumber=node))  # includes reference
            return mbs.AddObject(ObjectConnectorCoordinateVector(
                markerNumbers=[mGroundAll, mNode], scalingMarker0=np.zeros((1, 4)),
                constraintUserFunction=uf_constraint, jacobianUserFunction=uf_jacobian))

        def make_rotation_coordinate_constraint(node, which):
            # rotation coordinate (displacement from the reference angle) = phi(t) - phi(0)
            ref = (phi1_0, phi2_0)[which]

            def uf_offset(mbs_, t, itemNumber, lOffset):
                return angles_at(t)[which] - ref

            return mbs.AddObject(ObjectConnectorCoordinate(
                markerNumbers=[mGroundCoord, coord_marker(node, 2)], offsetUserFunction=uf_offset))

        make_rot = make_rotation_coordinate_constraint if ge2d else make_rotation_constraint
        make_rot(nodes1[0], 0)
        make_rot(nodes2[0], 1)

        # point masses (hinge mass on link-1 end node) and gravity
        gvec = [0.0, -GRAVITY, 0.0]
        for node, mass in ((nodes1[-1], M_HINGE), (nodes2[-1], M_TIP)):
            mbs.AddObject(ObjectMassPoint2D(nodeNumber=node, mass=mass))
            mbs.AddLoad(LoadForceVector(markerNumber=mbs.AddMarker(MarkerNodePosition(nodeNumber=node)),
                                        loadVector=[0.0, -GRAVITY * mass, 0.0]))
        for b in bodies1 + bodies2:
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                             loadVector=gvec))

        sA = mbs.AddSensor(SensorNode(nodeNumber=nodes1[-1], storeInternal=True, writeToFile=False,
                                      outputVariableType=exu.OutputVariableType.Position))
        sTip = mbs.AddSensor(SensorNode(nodeNumber=nodes2[-1], storeInternal=True, writeToFile=False,
                                        outputVariableType=exu.OutputVariableType.Position))
        # root-node slope vectors: to check the prescribed rotations after the run
        sR1 = mbs.AddSensor(SensorNode(nodeNumber=nodes1[0], storeInternal=True, writeToFile=False,
                                       outputVariableType=exu.OutputVariableType.CoordinatesTotal))
        sR2 = mbs.AddSensor(SensorNode(nodeNumber=nodes2[0], storeInternal=True, writeToFile=False,
                                       outputVariableType=exu.OutputVariableType.CoordinatesTotal))
        mbs.Assemble()

        def settings():
            return quiet_settings(exu, workdir.name, h, verbose=max(1, int(verbose)))

        log_name = os.path.join(workdir.name, "exudyn_console.txt")

        def quiet_solve(run, what):
            """Run an Exudyn solver with its console output sent to a temp file."""
            if verbose:
                ok, err = run(), None
            else:
                cfg = exu.config
                saved_console, saved_dir = cfg.printToConsole, cfg.outputDirectory
                redirect = not cfg.printToFile  # leave a caller's own Exudyn log alone
                err = None
                cfg.printToConsole = False
                try:
                    if redirect:
                        cfg.outputDirectory = ""
                        exu.SetWriteToFile(filename=log_name, flagWriteToFile=True, flagAppend=True,
                                          flagFlushAlways=True)
                    ok = run()
                except Exception as exc:  # exudyn.SolverError and friends
                    ok, err = False, exc
                finally:
                    if redirect:
                        exu.SetWriteToFile("", False)
                        cfg.outputDirectory = saved_dir
                    cfg.printToConsole = saved_console
            if not ok:
                log = ""
                if os.path.exists(log_name):
                    with open(log_name, errors="replace") as fh:
                        log = fh.read()[-3000:]
                raise RuntimeError(f"Exudyn {what} failed: {err}\n{log}") from err

        # ---- static equilibrium at t = 0 (prescribed rotations at their t=0 values)
        t_static0 = time.perf_counter()
        ss = settings()
        ss.solution.sensors.active = False
        ss.staticSolver.numberOfLoadSteps = 1
        ss.staticSolver.newton.relativeTolerance = NEWTON_TOL["static_rel"] * tol_scale
        ss.staticSolver.newton.absoluteTolerance = NEWTON_TOL["static_abs"]
        quiet_solve(lambda: mbs.SolveStatic(ss, updateInitialValues=True), "static equilibrium")
        n_ode2 = mbs.systemData.ODE2Size()
        # start from rest: zero initial velocities (static solve leaves them zero anyway)
        mbs.systemData.SetODE2Coordinates_t(coordinates=np.zeros(n_ode2),
                                            configuration=exu.ConfigurationType.Initial)
        hingeA_static = np.array(mbs.GetNodeOutput(nodes1[-1], exu.OutputVariableType.Position))[:2]
        tip_static = np.array(mbs.GetNodeOutput(nodes2[-1], exu.OutputVariableType.Position))[:2]
        static_time = time.perf_counter() - t_static0

        # ---- dynamic run
        ss = settings()
        # fixed step h: a Newton failure raises instead of halving h
        generalized_alpha(ss, h, n_steps, rho_inf, NEWTON_TOL["dyn_rel"] * tol_scale, NEWTON_TOL["dyn_abs"])
        state["static"] = False
        build_time = time.perf_counter() - t_build0

        t_dyn0, c_dyn0 = time.perf_counter(), time.process_time()
        quiet_solve(lambda: mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha),
                    "generalized-alpha run")
        wall_time = time.perf_counter() - t_dyn0
        cpu_time = time.process_time() - c_dyn0

        dA = np.array(mbs.GetSensorStoredData(sA))
        dT = np.array(mbs.GetSensorStoredData(sTip))
        dR1 = np.array(mbs.GetSensorStoredData(sR1))
        dR2 = np.array(mbs.GetSensorStoredData(sR2))
    finally:
        workdir.cleanup()

    t = dA[:, 0]
    if len(t) != n_steps + 1 or abs(t[-1] - n_steps * h) > 1e-9:
        raise RuntimeError(f"unexpected sensor time grid ({len(t)} samples, t_end={t[-1]})")
    hinge_a = dA[:, 1:3]
    tip = dT[:, 1:3]

    # deflections w.r.t. the ideal rigid robot
    phi = np.array([rigid_angles(tt, hold_after_T) for tt in t])
    hinge_rigid = L_LINK * np.column_stack([np.cos(phi[:, 0]), np.sin(phi[:, 0])])
    tip_rigid = ideal_tip(t, hold_after_T)
    dA_ = hinge_a - hinge_rigid
    # achieved absolute root rotations (slope direction) vs prescribed phi1, phi2
    if ge2d:   # NodeRigidBody2D: (x, y, phi)
        rot1, rot2 = dR1[:, 3], dR2[:, 3]
    else:      # NodePoint2DSlope1: the slope (x', y') gives the section angle
        rot1 = np.arctan2(dR1[:, 4], dR1[:, 3])
        rot2 = np.arctan2(dR2[:, 4], dR2[:, 3])
    wrap = lambda a: (a + np.pi) % (2.0 * np.pi) - np.pi
    rotation_error = max(np.abs(wrap(rot1 - phi[:, 0])).max(), np.abs(wrap(rot2 - phi[:, 1])).max())
    dT_ = tip - tip_rigid

    def sample(values, t_query):
        idx = [int(np.argmin(np.abs(t - tq))) for tq in t_query]
        if max(abs(t[i] - tq) for i, tq in zip(idx, t_query)) > 1e-9 + 0.5 * h:
            raise RuntimeError("output instants not available in the sensor data")
        return values[idx]

    t22 = np.round(np.arange(0, 67) * 0.01, 10)
    t23 = np.round(np.arange(0, 51) * 0.01, 10)
    t22 = t22[t22 <= t[-1] + 1e-9]
    t23 = t23[t23 <= t[-1] + 1e-9]
    eq22 = sample(np.sqrt(dA_[:, 1] ** 2 + dT_[:, 1] ** 2), t22)
    eq23 = sample(np.sqrt(dT_[:, 0] ** 2 + dT_[:, 1] ** 2), t23)

    return {
        "t": t,
        "tip": tip,
        "hinge_a": hinge_a,
        "eq22": eq22,
        "eq23": eq23,
        "t_eq22": t22,
        "t_eq23": t23,
        "wall_time_s": wall_time,
        "cpu_time_s": cpu_time,
        "build_time_s": build_time,
        "static_time_s": static_time,
        "tip_static": tip_static,
        "hinge_a_static": hingeA_static,
        "n_coordinates": n_ode2,
        "rotation_error_max": float(rotation_error),
    }


if __name__ == "__main__":
    designs = {
        "design 1": [45.40e-3, 32.76e-3, 37.99e-3, 26.83e-3],
        "design 2": [47.88e-3, 34.51e-3, 42.11e-3, 30.08e-3],
    }
    for name, d in designs.items():
        r = simulate_exudyn(d)
        print(f"{name}: d = {[round(x * 1e3, 2) for x in d]} mm, n_sub = 2, "
              f"{r['n_coordinates']} ODE2 coordinates, {len(r['t'])} samples")
        print(f"  max eq22 = {r['eq22'].max() * 1e3:.5f} mm (at t = {r['t_eq22'][r['eq22'].argmax()]:.2f} s)"
              f"   max eq23 = {r['eq23'].max() * 1e3:.5f} mm (at t = {r['t_eq23'][r['eq23'].argmax()]:.2f} s)")
        print(f"  eq22(0) (static sag) = {r['eq22'][0] * 1e3:.5f} mm, "
              f"max |rotation constraint error| = {r['rotation_error_max']:.1e} rad")
        print(f"  build {r['build_time_s']:.4f} s (incl. static {r['static_time_s']:.4f} s), "
              f"dynamic solve {r['wall_time_s']:.3f} s")
    print("mesh convergence, design 1 (h = 5e-4, rho_inf = 0.5; change = to the next finer mesh):")
    for element in ELEMENTS:
        rows = [(ns, simulate_exudyn(designs["design 1"], n_sub=ns, element=element)) for ns in (1, 2, 4, 8)]
        for (ns, r), nxt in zip(rows, rows[1:] + [None]):
            m = r["eq22"].max()
            change = "" if nxt is None else f"   change {abs(nxt[1]['eq22'].max() - m) / m * 100:.3f} %"
            print(f"  {element:4s} {2 * ns:2d} elements per link: max eq22 = {m * 1e3:.6f} mm   "
                  f"max eq23 = {r['eq23'].max() * 1e3:.6f} mm   dynamic solve {r['wall_time_s']:.3f} s "
                  f"(CPU {r['cpu_time_s']:.3f} s){change}")
