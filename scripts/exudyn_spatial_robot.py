"""Independent check of problems/spatial_robot.py: the same spatial robot in Exudyn, a mesh sequence, the
deviation histories compared and the time of one simulation against the fastest mesh-converged Exudyn model.

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6). The module imports
without exudyn; only :func:`simulate_exudyn` needs it. Nothing here imports casmbs except
:func:`casmbs_histories` (the comparison in ``main``).

Model (SI units), the specification of problems/spatial_robot.py written again from scratch
-------------------------------------------------------------------------------------------
* a turret node at the origin carrying a rigid body of 1 kg, 0.01 kg m^2 about each axis, turned about z by
  the yaw drive psi(t) (``ObjectJointGeneric`` to the ground, every axis locked, the rotation about the
  joint frame's z prescribed by ``offsetUserFunction``);
* link 1 (0.6 m) from the origin at theta1_0 = 120 deg from the horizontal in the x-z plane, link 2 (0.6 m)
  from its end at theta1_0 - theta2_0 = -30 deg; ``n_el`` elements per link, ``design_elements`` diameters
  per link (d1, d2 on link 1, d3, d4 on link 2; the start 50 mm), aluminium tube E = 72e9 Pa, nu = 0.3,
  rho = 2700 kg/m^3, inner diameter 0.8 d: EA, EI (both bending axes), G J with J = 2 I, rotary inertia
  rho (2 I, I, I), rho A. casmbs's beam is Euler-Bernoulli here (no shear compliance): Exudyn's
  shear-deformable element gets the shear stiffness ``SHEAR_PENALTY`` x G A (the remaining shear
  flexibility, 3 EI / (100 G A L^2), is 5.5e-5 of a cantilever's bending deflection at 50 mm);
* the shoulder: link 1's root node on the turret node, every axis locked, the rotation about the turret's
  horizontal axis (0, -1, 0) prescribed to phi1(t) - theta1_0 (a positive rotation raises the link); the
  elbow: link 2's root node on link 1's end node, the rotation about the same axis fixed in link 1's end
  prescribed to the relative phi2(t) - phi1(t) - (phi2(0) - phi1(0)) (the elbow motor);
* point masses 2 kg at the elbow A (link 1's end node) and 1 kg at the tip (``ObjectRigidBody`` of no
  rotary inertia on the node), gravity 9.81 m/s^2 along -z on every mass;
* the drives are the rigid inverse kinematics of the straight tip line p(t) = p_0 + D(t) (1, 1, 1), D the
  paper's Eq. (21) with amplitude 0.3 m over T = 0.5 s, held after T: psi = atan2(p_y, p_x), and the planar
  2-link inverse in the vertical plane of (sqrt(p_x^2 + p_y^2), p_z) on the start's elbow branch;
* static equilibrium at t = 0 (the drives frozen at their t = 0 values), then generalized-alpha (index 3),
  rho_inf = 0.5, the step h of the casmbs run;
* outputs: the deflections (flexible minus rigid position) of A and the tip, each (x, y, z); the rigid A is
  L (cos phi1 cos psi, cos phi1 sin psi, sin phi1), the rigid tip p(t); the eq22 measure sqrt(dzA^2 + dztip^2).

Element: ``ObjectBeamGeometricallyExact`` (Simo-Reissner, linear interpolation, one integration point,
``NodeRigidBodyEP``) against casmbs's corotational cubic-Hermite 3-D beam: two discretisations of the same
continuum. The mesh sequence 2, 4, 8, ... elements per link gives Exudyn's mesh error; its reference is the
two finest meshes extrapolated at order 2. The mesh-converged Exudyn model is the coarsest whose eq22 history
is within ``--tol`` (max |difference| / max) of that reference; casmbs is measured against the same reference.

Timing: CPU seconds (``time.process_time``, one process, Exudyn on one thread) of one dynamic simulation,
the build and the static start apart, for casmbs and for each Exudyn mesh; the ratio is casmbs's one
simulation over the fastest converged Exudyn simulation (issue 25's target: at most 0.15).

Measured (exudyn 1.13.6, the start design 50 mm, on a loaded 2-core machine): full (h = 1 ms, 0.5 s, 2 cubic
beams per link), max eq22 0.388541 mm; Exudyn 4 / 8 / 16 / 32 / 64 elements per link 2.0e-2 / 6.4e-3 / 1.6e-3 /
4.1e-4 / 1.0e-4 from the 32/64 extrapolation (order 2), casmbs 1.6e-4 (dzA 2.9e-4, dztip 1.6e-4); the fastest
converged Exudyn model (32 per link) 8.8 to 10.0 s CPU, casmbs's one simulation 0.086 s with its kernels compiled
(chord stepper; ratio 0.010) and 5.0 s uncompiled (Newton stepper, a spatial model's default; ratio 0.50). SMALL:
casmbs 1.2e-4 from the extrapolation, the ratio 0.30 to 0.34 uncompiled; at the nested optimum of
``--set limit=1.2e-4`` (d = 52.39614, 52.28508 mm, casmbs max 0.120000 mm) Exudyn's extrapolation gives 0.120017 mm.

Run: ``PYTHONPATH=$PWD python scripts/exudyn_spatial_robot.py [--small] [--n-el 2,4,8,16,32] [--tol 1e-3]``
(``CASMBS_COMPILE=1``: casmbs's step kernels compiled to C, :class:`casmbs.dynamics.simulate.Simulator`; a spatial
model's are not by default); ``--design d1,d2,... --set limit=...`` re-simulates an optimum in both.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exudyn_setup import quiet_settings

L_LINK = 0.6
E, NU, RHO, INNER_RATIO = 72e9, 0.3, 2700.0, 0.8
M_A, M_TIP, M_TURRET, J_TURRET = 2.0, 1.0, 1.0, 0.01
GRAVITY = 9.81
THETA1_0, THETA2_0 = math.radians(120.0), math.radians(150.0)
T_MOVE, AMPLITUDE, LINE = 0.5, 0.3, np.array([1.0, 1.0, 1.0])
#: Exudyn's shear stiffness over G A: casmbs's tube beam here is Euler-Bernoulli
SHEAR_PENALTY = 100.0
#: Exudyn's own messages on the console (its solvers' failures say why there)
VERBOSE = False
#: Newton's tolerances: the residual's reduction within a step, and its norm over the number of coordinates (N;
#: Exudyn's absolute test). The residual stalls near 2e-6 N at 4 elements per link, and near 1e-6 of a step's
#: first residual at 32 elements over the full 0.5 s (h = 1 ms), the round-off of the shear stiffness
#: SHEAR_PENALTY G A / element length, so the absolute one is ABS_TOL_PER_ELEMENT x n_el and a step that still
#: stalls is halved (Exudyn's adaptive step, the output interpolated on the grid: ``reduced_steps``). On SMALL,
#: relative 1e-8 instead of 1e-5 changes the eq22 maxima by at most 1e-6 mm (0.140141 against 0.140140 mm at 64
#: elements) and takes 2 to 4 times Exudyn's CPU time
NEWTON_REL_TOL, ABS_TOL_PER_ELEMENT = 1e-5, 2.5e-6
#: the settings of problems/spatial_robot.py (h s, t_end s, design elements per link) and its SMALL variant
FULL = {"h": 1e-3, "t_end": 0.5, "design_elements": 2}
SMALL = {"h": 4e-3, "t_end": 0.04, "design_elements": 1}
OUTPUTS = ("dxA", "dyA", "dzA", "dxtip", "dytip", "dztip")


# -- the rigid motion (closed form) -------------------------------------------------------------------------
def start_angles() -> tuple:
    """Absolute angles (phi1, phi2) of the links in their vertical plane at t = 0, rad."""
    return THETA1_0, THETA1_0 - THETA2_0


def tip_line(t: float) -> np.ndarray:
    """The ideal tip p(t) (3,), m: p_0 + D(t) LINE, D of Eq. (21) held after T."""
    ph1, ph2 = start_angles()
    p0 = np.array([L_LINK * (math.cos(ph1) + math.cos(ph2)), 0.0, L_LINK * (math.sin(ph1) + math.sin(ph2))])
    tt = min(t, T_MOVE)
    D = AMPLITUDE / T_MOVE * (tt - T_MOVE / (2 * math.pi) * math.sin(2 * math.pi * tt / T_MOVE))
    return p0 + D * LINE


def drive_angles(t: float) -> tuple:
    """(psi, phi1, phi2), rad: yaw, and the links' absolute angles in the vertical plane (elbow branch of t = 0)."""
    p = tip_line(t)
    r, z = math.hypot(p[0], p[1]), p[2]
    ph1_0, ph2_0 = start_angles()
    branch = 1.0 if (ph2_0 - ph1_0 + math.pi) % (2 * math.pi) - math.pi >= 0 else -1.0
    e = branch * math.acos((r * r + z * z - 2 * L_LINK ** 2) / (2 * L_LINK ** 2))
    phi1 = math.atan2(z, r) - math.atan2(L_LINK * math.sin(e), L_LINK + L_LINK * math.cos(e))
    return math.atan2(p[1], p[0]), phi1, phi1 + e


def joint_offsets(t: float) -> tuple:
    """The prescribed joint rotations (yaw, shoulder, elbow) from the reference, rad."""
    psi, phi1, phi2 = drive_angles(t)
    ph1_0, ph2_0 = start_angles()
    return psi, phi1 - ph1_0, (phi2 - phi1) - (ph2_0 - ph1_0)


def joint_rates(t: float, dt: float = 1e-6) -> tuple:
    """Their time derivatives (central differences, rad/s; Exudyn's ``offsetUserFunction_t``)."""
    a, b = joint_offsets(t + dt), joint_offsets(max(t - dt, 0.0))
    return tuple((x - y) / (t + dt - max(t - dt, 0.0)) for x, y in zip(a, b))


def rigid_points(t: float) -> tuple:
    """The rigid elbow A and tip (3,) each, m."""
    psi, phi1, _ = drive_angles(t)
    A = L_LINK * np.array([math.cos(phi1) * math.cos(psi), math.cos(phi1) * math.sin(psi), math.sin(phi1)])
    return A, tip_line(t)


# -- the Exudyn model -----------------------------------------------------------------------------------------
def tube(d: float) -> tuple:
    """(A m^2, I m^4) of the tube of outer diameter d, inner 0.8 d."""
    di = INNER_RATIO * d
    return math.pi / 4 * (d * d - di * di), math.pi / 64 * (d ** 4 - di ** 4)


def link_rotation(phi: float) -> np.ndarray:
    """A link node's axes: x along the link at elevation phi in the x-z plane, y = (0, 1, 0)."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def frame_of(axis) -> np.ndarray:
    """A joint frame (global axes as columns) whose z is ``axis``."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _settings(exu, workdir: str, h: float):
    ss = quiet_settings(exu, workdir, h)
    ss.parallel.numberOfThreads = 1
    return ss


def simulate_exudyn(n_el: int = 8, h: float = 1e-3, t_end: float = 0.5, design=None, design_elements: int = 2,
                    rho_inf: float = 0.5) -> dict:
    """Simulate with ``n_el`` elements per link; ``design`` the outer diameters (m) of the design elements from
    the base (default 50 mm each). Returns ``t`` (N+1,), ``dev`` {output: (N+1,)} m, ``eq22`` (N+1,) m,
    ``cpu_s`` / ``wall_s`` of the dynamic run, ``build_s`` (model, static start), ``n_coordinates``,
    ``reduced_steps`` (the steps Exudyn added where Newton stalled; then the output is interpolated on the grid)."""
    try:
        import exudyn as exu
        from exudyn.itemInterface import (
            LoadMassProportional, MarkerBodyMass, MarkerBodyRigid, MarkerNodeRigid, NodeRigidBodyEP,
            ObjectBeamGeometricallyExact, ObjectGround, ObjectJointGeneric, ObjectRigidBody, SensorNode)
        from exudyn.rigidBodyUtilities import RotationMatrix2EulerParameters
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("simulate_exudyn needs the optional benchmark dependency 'exudyn'") from exc
    ne = design_elements
    design = np.full(2 * ne, 0.05) if design is None else np.asarray(design, float)
    if design.shape != (2 * ne,) or n_el % ne:
        raise ValueError(f"design: {2 * ne} diameters and n_el a multiple of {ne} expected, got {design!r}, {n_el}")
    n_steps = int(round(t_end / h))
    G = E / (2 * (1 + NU))
    state = {"static": True}
    tb0 = time.perf_counter()
    workdir = tempfile.TemporaryDirectory(prefix="exudyn_spatial_robot_")
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        ground = mbs.AddObject(ObjectGround())

        def node(pos, R):
            return mbs.AddNode(NodeRigidBodyEP(referenceCoordinates=list(pos) + list(RotationMatrix2EulerParameters(R))))

        def mass_on(n, m, inertia=0.0):
            body = mbs.AddObject(ObjectRigidBody(nodeNumber=n, mass=m, inertia=[inertia] * 3 + [0.0] * 3))
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=body)),
                                             loadVector=[0.0, 0.0, -GRAVITY]))

        def section(d):
            A, I = tube(d)
            s = exu.BeamSection()
            s.stiffnessMatrix = np.diag([E * A, SHEAR_PENALTY * G * A, SHEAR_PENALTY * G * A, G * 2 * I, E * I, E * I])
            s.inertia = np.diag([RHO * 2 * I, RHO * I, RHO * I])
            s.massPerLength = RHO * A
            return s

        turret = node(np.zeros(3), np.eye(3))
        mass_on(turret, M_TURRET, J_TURRET)
        ph1, ph2 = start_angles()
        links, beams = [], []
        origin = np.zeros(3)
        for link, phi in enumerate((ph1, ph2)):
            R = link_rotation(phi)
            ex = R[:, 0]
            nodes = [node(origin + L_LINK * i / n_el * ex, R) for i in range(n_el + 1)]
            for i in range(n_el):
                sec = section(design[ne * link + i * ne // n_el])
                beams.append(mbs.AddObject(ObjectBeamGeometricallyExact(nodeNumbers=[nodes[i], nodes[i + 1]],
                                                                        length=L_LINK / n_el, sectionData=sec)))
            links.append((nodes, R))
            origin = origin + L_LINK * ex
        (l1, R1), (l2, R2) = links
        mass_on(l1[-1], M_A)
        mass_on(l2[-1], M_TIP)
        for b in beams:
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                             loadVector=[0.0, 0.0, -GRAVITY]))

        def marker(n, R, Jf):
            """The joint frame Jf (global at the reference) in the node's reference frame R."""
            return mbs.AddMarker(MarkerNodeRigid(nodeNumber=n, localHT=exu.HT(rotation=R.T @ Jf)))

        def drive(m0, m1, which):
            def offset(mbs_, t, itemNumber, par):
                return [0.0] * 5 + [0.0 if state["static"] else joint_offsets(t)[which]]

            def rate(mbs_, t, itemNumber, par):
                return [0.0] * 5 + [0.0 if state["static"] else joint_rates(t)[which]]

            mbs.AddObject(ObjectJointGeneric(markerNumbers=[m0, m1], constrainedAxes=[1] * 6,
                                             offsetUserFunction=offset, offsetUserFunction_t=rate))

        Jz, Jh = frame_of((0.0, 0.0, 1.0)), frame_of((0.0, -1.0, 0.0))
        drive(mbs.AddMarker(MarkerBodyRigid(bodyNumber=ground, localHT=exu.HT(rotation=Jz))),
              marker(turret, np.eye(3), Jz), 0)
        drive(marker(turret, np.eye(3), Jh), marker(l1[0], R1, Jh), 1)
        drive(marker(l1[-1], R1, Jh), marker(l2[0], R2, Jh), 2)
        sensors = [mbs.AddSensor(SensorNode(nodeNumber=n, storeInternal=True, writeToFile=False,
                                            outputVariableType=exu.OutputVariableType.Position))
                   for n in (l1[-1], l2[-1])]
        mbs.Assemble()
        exu.config.printToConsole = VERBOSE
        ss = _settings(exu, workdir.name, h)
        ss.solution.sensors.writePeriod = 1.0
        ss.staticSolver.newton.relativeTolerance = NEWTON_REL_TOL
        ss.staticSolver.newton.absoluteTolerance = ABS_TOL_PER_ELEMENT * n_el
        if not mbs.SolveStatic(ss, updateInitialValues=True):
            raise RuntimeError(f"Exudyn static equilibrium failed (n_el = {n_el})")
        n_ode2 = mbs.systemData.ODE2Size()
        mbs.systemData.SetODE2Coordinates_t(coordinates=np.zeros(n_ode2), configuration=exu.ConfigurationType.Initial)
        state["static"] = False
        ss = _settings(exu, workdir.name, h)
        ti = ss.timeIntegration
        ti.startTime, ti.endTime, ti.numberOfSteps = 0.0, n_steps * h, n_steps
        ti.generalizedAlpha.spectralRadius = rho_inf
        ti.generalizedAlpha.useIndex2Constraints = False
        ti.generalizedAlpha.useNewmark = False
        ti.generalizedAlpha.computeInitialAccelerations = True
        ti.adaptiveStep = True                # only where Newton stalls (module docstring, NEWTON_REL_TOL)
        ti.minimumStepSize = h / 64
        ti.newton.relativeTolerance = NEWTON_REL_TOL
        ti.newton.absoluteTolerance = ABS_TOL_PER_ELEMENT * n_el
        ti.newton.maxIterations = 50
        build = time.perf_counter() - tb0
        t0, c0 = time.perf_counter(), time.process_time()
        if not mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha):
            raise RuntimeError(f"Exudyn generalized-alpha run failed (n_el = {n_el})")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        data = [np.array(mbs.GetSensorStoredData(s)) for s in sensors]
    finally:
        exu.config.printToConsole = True
        workdir.cleanup()
    t, grid = data[0][:, 0], np.linspace(0.0, n_steps * h, n_steps + 1)
    if abs(t[0]) > 1e-12 or abs(t[-1] - grid[-1]) > 1e-9 * h:
        raise RuntimeError(f"unexpected sensor times ({len(t)} samples from {t[0]} to {t[-1]} s, expected 0 to {grid[-1]})")
    reduced = len(t) - len(grid)
    if reduced or np.abs(t - grid).max() > 1e-9 * h:
        data = [np.column_stack([grid] + [np.interp(grid, t, d[:, j]) for j in (1, 2, 3)]) for d in data]
        t = grid
    rigid = [rigid_points(tt) for tt in t]
    dA = data[0][:, 1:4] - np.array([r[0] for r in rigid])
    dT = data[1][:, 1:4] - np.array([r[1] for r in rigid])
    dev = dict(zip(OUTPUTS, list(dA.T) + list(dT.T)))
    return {"t": t, "dev": dev, "eq22": np.hypot(dev["dzA"], dev["dztip"]), "cpu_s": cpu, "wall_s": wall,
            "build_s": build, "n_coordinates": n_ode2, "reduced_steps": reduced}


# -- casmbs, and the comparison -------------------------------------------------------------------------------
def casmbs_histories(small: bool = False, design=None, **overrides) -> dict:
    """casmbs's run of problems/spatial_robot.py (``small``: its SMALL variant) at ``design`` (m; default its
    start): ``t``, ``dev``, ``eq22``, ``cpu_s`` / ``wall_s`` of one simulation (the build apart), ``build_s``,
    ``path`` (compiled or not), ``params``, ``design``."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import output_histories, simulator_for

    mod = load_problem_module(str(root / "problems" / "spatial_robot.py"))
    problem = mod.build(**{**(mod.SMALL if small else {}), **overrides})
    tb = time.perf_counter()
    sim = simulator_for(problem, "eq22")
    build = time.perf_counter() - tb
    t0, c0 = time.perf_counter(), time.process_time()
    design = problem.design0 if design is None else np.asarray(design, dtype=float)
    traj = sim.run(design)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = output_histories(problem, traj)
    return {"t": traj.t, "dev": {k: out[k] for k in OUTPUTS}, "eq22": np.hypot(out["dzA"], out["dztip"]),
            "cpu_s": cpu, "wall_s": wall, "build_s": build,
            "path": f"{traj.stats.get('stepper', traj.stats.get('path'))} stepper, "
                    f"{'compiled' if traj.stats.get('compiled') else 'not compiled'}",
            "params": problem.params, "design": design}


def relative_difference(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a - ref| over time / max |ref|."""
    return float(np.abs(np.asarray(a) - np.asarray(ref)).max() / np.abs(np.asarray(ref)).max())


def extrapolated(coarse: np.ndarray, fine: np.ndarray, order: float = 2.0) -> np.ndarray:
    """Richardson extrapolation of two meshes, the fine one of twice the elements."""
    return fine + (fine - coarse) / (2.0 ** order - 1.0)


def compare(c: dict, runs: dict, tol: float) -> dict:
    """The mesh study: the reference (the two finest Exudyn meshes extrapolated), every mesh's and casmbs's
    eq22 difference from it, the fastest converged mesh and the timing ratio."""
    meshes = sorted(runs)
    ref = extrapolated(runs[meshes[-2]]["eq22"], runs[meshes[-1]]["eq22"]) if len(meshes) > 1 else runs[meshes[-1]]["eq22"]
    err = {n: relative_difference(runs[n]["eq22"], ref) for n in meshes}
    converged = [n for n in meshes if err[n] <= tol]
    fastest = min(converged, key=lambda n: runs[n]["cpu_s"]) if converged else None
    rows = {"reference_max_m": float(np.abs(ref).max()), "exudyn_error": err, "converged": fastest,
            "casmbs_error": relative_difference(c["eq22"], ref),
            "casmbs_components": {k: relative_difference(c["dev"][k], ref_k) for k, ref_k in
                                  ((k, extrapolated(runs[meshes[-2]]["dev"][k], runs[meshes[-1]]["dev"][k])
                                    if len(meshes) > 1 else runs[meshes[-1]]["dev"][k]) for k in ("dzA", "dztip"))}}
    if fastest is not None:
        rows["ratio_cpu"] = c["cpu_s"] / runs[fastest]["cpu_s"]
    as_accurate = [n for n in meshes[:-1] if err[n] <= rows["casmbs_error"]]   # the finest mesh is half the reference
    rows["as_accurate"] = min(as_accurate, key=lambda n: runs[n]["cpu_s"]) if as_accurate else None
    if rows["as_accurate"] is not None:
        rows["ratio_cpu_as_accurate"] = c["cpu_s"] / runs[rows["as_accurate"]]["cpu_s"]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="problems/spatial_robot.py's SMALL variant")
    ap.add_argument("--n-el", default="2,4,8,16,32", help="Exudyn's meshes: elements per link")
    ap.add_argument("--tol", type=float, default=1e-3, help="mesh-converged: eq22 within tol x its maximum")
    ap.add_argument("--design", default=None, help="outer diameters in mm from the base, d1,d2,... (default: the "
                                                   "start, 50 mm), e.g. an optimum to re-simulate in Exudyn")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a PARAMS override of the casmbs problem that Exudyn's model does not read (limit)")
    ap.add_argument("--save", default="", help="an .npz file for the histories")
    args = ap.parse_args(argv)
    design = None if args.design is None else 1e-3 * np.array([float(x) for x in args.design.split(",")])
    sets = dict(kv.split("=", 1) for kv in args.set)
    if set(sets) - {"limit", "output_dt"}:
        raise SystemExit(f"--set: only limit and output_dt (the constraint, not the model), got {sorted(sets)}")
    c = casmbs_histories(args.small, design, **sets)
    spec = SMALL if args.small else FULL
    if not (math.isclose(c["params"]["h"], spec["h"]) and math.isclose(c["params"]["t_end"], spec["t_end"])):
        raise SystemExit(f"problems/spatial_robot.py's settings changed: {c['params']['h']}, {c['params']['t_end']}")
    print(f"casmbs ({'SMALL' if args.small else 'full'}, h = {spec['h']:g} s, {spec['t_end']:g} s, "
          f"{spec['design_elements']} beam(s) per link, {c['path']}; d = {', '.join(f'{1e3 * x:.5f}' for x in c['design'])} mm): max eq22 {1e3 * c['eq22'].max():.6f} mm, "
          f"one simulation {c['cpu_s']:.3f} s CPU ({c['wall_s']:.3f} s wall, build {c['build_s']:.1f} s)", flush=True)
    runs, saved = {}, {"t": c["t"], "casmbs_eq22": c["eq22"]}
    for n in [int(x) for x in args.n_el.split(",")]:
        r = simulate_exudyn(n, spec["h"], spec["t_end"], c["design"], spec["design_elements"])
        if len(r["t"]) != len(c["t"]) or np.abs(r["t"] - c["t"]).max() > 1e-9:
            raise SystemExit(f"Exudyn n_el = {n}: its time grid is not casmbs's")
        runs[n] = r
        saved[f"exudyn_{n}_eq22"] = r["eq22"]
        added = f", {r['reduced_steps']} steps added" if r["reduced_steps"] else ""
        print(f"Exudyn n_el = {n:3d} per link ({r['n_coordinates']} coordinates): max eq22 "
              f"{1e3 * r['eq22'].max():.6f} mm, {r['cpu_s']:.3f} s CPU ({r['wall_s']:.3f} s wall{added}); "
              f"casmbs - Exudyn: {relative_difference(c['eq22'], r['eq22']):.3g} of its max", flush=True)
    res = compare(c, runs, args.tol)
    print(f"reference (Exudyn n_el = {sorted(runs)[-2]}, {sorted(runs)[-1]} extrapolated): max eq22 "
          f"{1e3 * res['reference_max_m']:.6f} mm")
    print("Exudyn mesh errors (max |difference| / max): "
          + ", ".join(f"{n}: {e:.2e}" for n, e in res["exudyn_error"].items()))
    print(f"casmbs error: eq22 {res['casmbs_error']:.2e}; dzA {res['casmbs_components']['dzA']:.2e}, "
          f"dztip {res['casmbs_components']['dztip']:.2e}")
    if res["converged"] is None:
        print(f"no Exudyn mesh within tol = {args.tol:g}: refine --n-el")
        return 1
    n = res["converged"]
    print(f"fastest converged Exudyn model (within {args.tol:g}): n_el = {n} per link, {runs[n]['cpu_s']:.3f} s CPU; "
          f"casmbs one simulation / it = {res['ratio_cpu']:.3f} (target <= 0.15)")
    n = res["as_accurate"]
    print(f"Exudyn as accurate as casmbs ({res['casmbs_error']:.2e}): "
          + (f"n_el = {n} per link, {runs[n]['cpu_s']:.3f} s CPU; casmbs / it = {res['ratio_cpu_as_accurate']:.3f}"
             if n is not None else "none of the meshes but the finest (the reference's own)"))
    if args.save:
        np.savez(args.save, **saved)
    return 0


if __name__ == "__main__":
    sys.exit(main())
