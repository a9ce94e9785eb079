"""Independent check of problems/slider_crank.py: the same flexible slider-crank in Exudyn, and a comparison.

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6).
The module imports without exudyn; only :func:`simulate_exudyn` needs it. Nothing here
imports casmbs except :func:`casmbs_run` and :func:`_reference` (the comparison in ``main``).

Model (SI units), the specification of problems/slider_crank.py written again from scratch
---------------------------------------------------------------------------------------
* crank pin B prescribed on the circle of radius r = 0.15 m about the origin (a rigid crank,
  its inertia irrelevant): B(t) = r (cos phi, sin phi), the rod free to rotate at B;
* connecting rod BC of L = 0.30 m, steel E = 2e11 Pa, rho = 7870 kg/m^3, solid rectangle
  8 mm wide (out of plane) with height h_k (in plane) on design element k (equal lengths
  from B), each design element ``n_sub`` elements; along +x at t = 0 (top dead centre);
* C on the x axis (prismatic joint y_C = 0, the rod free to rotate at C), slider point mass
  0.075552 kg at C; no gravity;
* drive ``constant``: phi = omega t, omega = 150 rad/s, start from the rigid motion at
  t = 0 (rod undeformed, rigid velocities, consistent accelerations, see below);
  drive ``ramp``: phi(t) = omega (t^2/(2T) + T/(4 pi^2)(cos(2 pi t/T) - 1)) for t < T,
  omega (t - T/2) after, from static equilibrium at rest (no gravity: undeformed);
* generalized-alpha (index 3), h = 5e-5 s, rho_inf = 0.5, horizon 0.1 s;
* measure |n_r . (p_mid - p_mid,rigid)| at t = 1, 2, ..., 100 ms, n_r the normal of the
  rigid rod's chord, p_mid the rod's midpoint node (closed-form rigid slider-crank).

Element: ``ObjectANCFCable2D`` (Euler-Bernoulli, cubic Hermite ANCF with nodal position
and slope, geometrically nonlinear, consistent mass, no rotary inertia, no shear), as in
scripts/exudyn_four_bar.py; B's prescribed position is two ``ObjectConnectorCoordinate``
with time-dependent offsets (user functions), the guide one with offset 0. casmbs uses
corotational Euler-Bernoulli beams in absolute nodal coordinates (x, y, theta) with rotary
inertia: two discretisations of the same continuum.

Rigid start in Exudyn (drive ``constant``): the initial displacements are zero (the mesh is
built in the rigid configuration at t = 0); the initial velocities are set with
``SetODE2Coordinates_t`` to the rigid velocity field of the rod, v(s) = v_B + phi2_dot
e_z x (p(s) - B) for the positions and phi2_dot (-sin phi2, cos phi2) for the slopes, with
v_B = r omega (-sin phi, cos phi), phi2_dot = -r omega cos(phi) / (L cos phi2). Exudyn's
own initial accelerations ignore the accelerations of user-function constraints (its
documentation says so; here B's centripetal acceleration r omega^2 = 3375 m/s^2), so
they are computed here from the index-1 system [M C^T; C 0] [a; lambda] = [f; gamma],
with M, C from ``exudyn.solver.ComputeLinearizedSystem``, f = 0 (undeformed, no ANCF
velocity terms, no gravity) and gamma the constraints' second time derivative, and set with
``SetODE2Coordinates_tt`` (``computeInitialAccelerations = False``). casmbs does the same
(consistent accelerations of the DAE with its twice differentiated constraints). Measured:
Exudyn's own initial accelerations give the same results to 1e-13 (B's centripetal
acceleration at t = 0 is along the rod, an axial mode that generalized alpha damps); the
rigid velocities are what matters. Drive ``ramp``: at rest with phi_dot(0) = phi_ddot(0) = 0,
so zero initial accelerations are consistent.

Newton: residual tolerances 1e-8 relative, 1e-6 N absolute (the rod at rest has a round-off
residual of ~1e-8 N from EA = 1.3e7 N, above the four-bar's 1e-10; without it the static
solve and the ramp's first steps never converge).

Measured (``PYTHONPATH=$PWD python scripts/exudyn_slider_crank.py --n-sub 1,2,4,8``, h = 5e-5 s,
0.1 s), max measure casmbs / Exudyn [mm] (relative difference):

=============  ==========================  ==========================  ==========================
design         n_sub = 2                   n_sub = 4                   n_sub = 8
=============  ==========================  ==========================  ==========================
start 8 mm     1.86612 / 1.85958 (0.35 %)  1.86222 / 1.86009 (0.11 %)  1.86111 / 1.86012 (0.05 %)
all 11 mm      0.94375 / 0.94319 (0.06 %)  0.94335 / 0.94324 (0.01 %)  0.94322 / 0.94325 (0.00 %)
12/9/7 mm      1.54960 / 1.55298 (-0.22 %) 1.54922 / 1.55267 (-0.22 %) 1.54919 / 1.55266 (-0.22 %)
=============  ==========================  ==========================  ==========================

(n_sub = 1: 1.14 %, 0.43 %; the meshes close in from both sides.) The uneven design's
-0.22 % that stays with the mesh is casmbs's rotary inertia, which the ANCF cable lacks: casmbs
with rhoI = 0 gives 1.55271 mm at n_sub = 4 (Exudyn 1.55267). Slider position and rod angle at
0.1 s agree within 5e-8 m and 5e-8 rad (their elastic parts are ~1e-5); Exudyn minus the IVP test set's
reference at 8 mm, n_sub = 2: -1.98e-7 rad, -1.83e-7 m (problem tolerance 3e-6). Drive ``ramp``,
T = 0.05 s (``--drive ramp --T-ramp 0.05``): 1.54455 / 1.54052 (0.26 %), 0.82265 / 0.82173
(0.11 %), 1.37857 / 1.37747 (0.08 %) at n_sub = 2; 0.07 %, 0.03 %, 0.01 % at n_sub = 4.

casmbs side of the ramp: through problems/slider_crank.py's own drive option once it has one
(PARAMS ``drive`` and a ramp-time key); until then :func:`_casmbs_ramp_standin` (the problem's
model with the crank pin's two prescribed-position rows replaced by the ramp).

Run: ``PYTHONPATH=$PWD python scripts/exudyn_slider_crank.py`` prints the table of the
maximum measure at three designs (casmbs and Exudyn, n_sub = 2 and 4), the slider position
and rod angle at t = 0.1 s, and Exudyn against the IVP test set. ``--drive ramp --T-ramp 0.05``
for the run-up drive; ``--exudyn-only`` skips casmbs.
"""
from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exudyn_setup import generalized_alpha, quiet_settings

R_CRANK, L_ROD = 0.15, 0.30
E_ST, RHO_ST, WIDTH = 2.0e11, 7870.0, 0.008
M_SLIDER, OMEGA = 0.075552, 150.0
DRIVES = ("constant", "ramp")
# absolute tolerances (N): the residual of the rod at rest is round-off of EA = 1.3e7 N (~1e-8 N),
# above the 1e-10 of the four-bar; 1e-6 N displaces the rod by ~1e-14 m
NEWTON_TOL = {"static_rel": 1e-8, "static_abs": 1e-6, "dyn_rel": 1e-8, "dyn_abs": 1e-6}


def crank_angle(t: float, drive: str = "constant", T: float = 0.05):
    """(phi, phi_dot, phi_ddot) of the crank at t [s] (rad, rad/s, rad/s^2)."""
    if drive == "constant":
        return OMEGA * t, OMEGA, 0.0
    if drive != "ramp":
        raise ValueError(f"drive {drive!r}: expected one of {DRIVES}")
    if t < T:
        a = 2 * math.pi / T
        return (OMEGA * (t * t / (2 * T) + T / (4 * math.pi ** 2) * (math.cos(a * t) - 1)),
                OMEGA * (t / T - math.sin(a * t) / (2 * math.pi)),
                OMEGA / T * (1 - math.cos(a * t)))
    return OMEGA * (t - T / 2), OMEGA, 0.0


def rigid_state(phi: float, phi_dot: float = 0.0):
    """Rigid slider-crank for crank angle phi: B, C, rod angle phi2 and its rate phi2_dot."""
    phi2 = math.asin(-R_CRANK * math.sin(phi) / L_ROD)
    phi2_dot = -R_CRANK * phi_dot * math.cos(phi) / (L_ROD * math.cos(phi2))
    B = R_CRANK * np.array([math.cos(phi), math.sin(phi)])
    C = np.array([B[0] + L_ROD * math.cos(phi2), 0.0])
    return B, C, phi2, phi2_dot


def section(h):
    """Area and second moment of area of the solid WIDTH x h rectangle (bending in the plane of h)."""
    return WIDTH * h, WIDTH * h ** 3 / 12.0


def simulate_exudyn(design_m, n_sub=2, h=5e-5, t_end=0.1, rho_inf=0.5, output_dt=1e-3,
                    drive="constant", T_ramp=0.05, exudyn_initial_accelerations=False):
    """Simulate the slider-crank with Exudyn.

    ``design_m``: the section heights (m) of the rod's design elements from B (2 to 4).
    Returns dict with ``t`` (N), ``instants`` (output_dt, 2 output_dt, ..., t_end),
    ``measure`` (m, at the instants), ``dmid`` (N, signed midpoint deflection, m),
    ``x_slider`` and ``rod_angle`` (N; m, rad: chord B -> C), ``constraint_error_max`` (m, B off
    its circle and C off the axis), ``wall_time_s``, ``n_coordinates``.
    ``exudyn_initial_accelerations``: use Exudyn's own initial accelerations instead of the consistent
    ones (for the comparison in the module docstring only: they miss B's centripetal acceleration).
    """
    try:
        import exudyn as exu
        from exudyn.itemInterface import (
            NodePoint2DSlope1, NodePointGround, ObjectANCFCable2D, ObjectMassPoint2D, MarkerNodeCoordinate,
            ObjectConnectorCoordinate, SensorNode)
        from exudyn.solver import ComputeLinearizedSystem
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise ImportError("simulate_exudyn needs the optional benchmark dependency 'exudyn'") from exc

    design_m = [float(d) for d in design_m]
    if not 2 <= len(design_m) <= 4 or min(design_m) <= 0:
        raise ValueError(f"design_m: 2 to 4 positive section heights in metres, got {design_m}")
    if drive not in DRIVES:
        raise ValueError(f"drive {drive!r}: expected one of {DRIVES}")
    if drive == "ramp" and not T_ramp > 0:
        raise ValueError(f"T_ramp: must be > 0 s, got {T_ramp!r}")
    n_design, n_sub = len(design_m), int(n_sub)
    n_el = n_design * n_sub
    if n_el % 2:
        raise ValueError(f"n_design x n_sub = {n_design} x {n_sub}: must be even (a node at the midpoint)")
    n_steps = int(round(t_end / h))
    tol_scale = max(1.0, (n_sub / 2.0) ** 2)
    state = {"static": False}

    def drive_at(t):
        return (0.0, 0.0, 0.0) if state["static"] else crank_angle(t, drive, T_ramp)

    workdir = tempfile.TemporaryDirectory(prefix="exudyn_slider_crank_")
    console = exu.config.printToConsole
    try:
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        nGround = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        mGround = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nGround, coordinate=0))

        # mesh in the configuration at t = 0 (phi = 0 for both drives: top dead centre, rod along +x)
        B0, _, phi2_0, _ = rigid_state(0.0)
        le = L_ROD / n_el
        c0, s0 = math.cos(phi2_0), math.sin(phi2_0)
        nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[B0[0] + k * le * c0, B0[1] + k * le * s0, c0, s0]))
                 for k in range(n_el + 1)]
        for k in range(n_el):
            A, I = section(design_m[k // n_sub])
            mbs.AddObject(ObjectANCFCable2D(nodeNumbers=[nodes[k], nodes[k + 1]], length=le,
                                            massPerLength=RHO_ST * A, bendingStiffness=E_ST * I,
                                            axialStiffness=E_ST * A, useReducedOrderIntegration=0))
        mbs.AddObject(ObjectMassPoint2D(nodeNumber=nodes[-1], mass=M_SLIDER))

        def cm(node, i):
            return mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=i))

        # B on the crank circle: displacement coordinates q = B(t) - B0 (reference at B0)
        def off_x(mbs_, t, itemNumber, lOffset):
            return R_CRANK * math.cos(drive_at(t)[0]) - B0[0]

        def off_x_t(mbs_, t, itemNumber, lOffset):
            phi, dphi, _ = drive_at(t)
            return -R_CRANK * math.sin(phi) * dphi

        def off_y(mbs_, t, itemNumber, lOffset):
            return R_CRANK * math.sin(drive_at(t)[0]) - B0[1]

        def off_y_t(mbs_, t, itemNumber, lOffset):
            phi, dphi, _ = drive_at(t)
            return R_CRANK * math.cos(phi) * dphi

        # constraint order (algebraic equations): B_x, B_y, C_y
        mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mGround, cm(nodes[0], 0)],
                                                offsetUserFunction=off_x, offsetUserFunction_t=off_x_t))
        mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mGround, cm(nodes[0], 1)],
                                                offsetUserFunction=off_y, offsetUserFunction_t=off_y_t))
        mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mGround, cm(nodes[-1], 1)]))

        sensors = [mbs.AddSensor(SensorNode(nodeNumber=n, storeInternal=True, writeToFile=False,
                                            outputVariableType=exu.OutputVariableType.Position))
                   for n in (nodes[0], nodes[n_el // 2], nodes[-1])]
        mbs.Assemble()
        n_ode2 = mbs.systemData.ODE2Size()

        def settings():
            return quiet_settings(exu, workdir.name, h)

        exu.config.printToConsole = False
        if drive == "constant":
            # rigid start: rod undeformed (displacements zero), rigid velocities, consistent accelerations
            phi, dphi, ddphi = crank_angle(0.0, drive, T_ramp)
            B, _, phi2, dphi2 = rigid_state(phi, dphi)
            vB = R_CRANK * dphi * np.array([-math.sin(phi), math.cos(phi)])
            v0 = np.zeros(n_ode2)
            for n in nodes:
                rel = np.array(mbs.GetNodeOutput(n, exu.OutputVariableType.Position))[:2] - B
                i = mbs.GetNodeODE2Index(n)
                v0[i:i + 2] = vB + dphi2 * np.array([-rel[1], rel[0]])
                v0[i + 2:i + 4] = dphi2 * np.array([-math.sin(phi2), math.cos(phi2)])
            M, _, _, CqT = ComputeLinearizedSystem(mbs, settings(), returnConstraintJacobian=True)
            M, Cq = np.asarray(M), np.asarray(CqT).T      # Exudyn returns the (n_ode2 x n_ae) block C^T
            mbs.systemData.SetODE2Coordinates_t(coordinates=v0, configuration=exu.ConfigurationType.Initial)
            # second time derivatives of the constraints' offsets (B_x, B_y; C_y has none)
            gamma = np.array([-R_CRANK * (math.cos(phi) * dphi ** 2 + math.sin(phi) * ddphi),
                              R_CRANK * (math.cos(phi) * ddphi - math.sin(phi) * dphi ** 2), 0.0])
            nc = Cq.shape[0]
            K = np.block([[M, Cq.T], [Cq, np.zeros((nc, nc))]])
            a0 = np.linalg.solve(K, np.concatenate([np.zeros(n_ode2), gamma]))[:n_ode2]
            mbs.systemData.SetODE2Coordinates_tt(coordinates=a0, configuration=exu.ConfigurationType.Initial)
        else:
            # static equilibrium at rest with the drive frozen at phi(0) = 0 (no gravity: undeformed)
            state["static"] = True
            ss = settings()
            ss.solution.sensors.active = False
            ss.staticSolver.newton.relativeTolerance = NEWTON_TOL["static_rel"] * tol_scale
            ss.staticSolver.newton.absoluteTolerance = NEWTON_TOL["static_abs"]
            if not mbs.SolveStatic(ss, updateInitialValues=True):
                raise RuntimeError("Exudyn static equilibrium failed")
            state["static"] = False
            mbs.systemData.SetODE2Coordinates_t(coordinates=np.zeros(n_ode2), configuration=exu.ConfigurationType.Initial)
            mbs.systemData.SetODE2Coordinates_tt(coordinates=np.zeros(n_ode2), configuration=exu.ConfigurationType.Initial)

        ss = settings()
        # constant drive: the consistent accelerations set above; ramp: at rest with phi_ddot(0) = 0,
        # so zero accelerations are consistent
        ti = generalized_alpha(ss, h, n_steps, rho_inf, NEWTON_TOL["dyn_rel"] * tol_scale, NEWTON_TOL["dyn_abs"],
                               initial_accelerations=exudyn_initial_accelerations)
        ti.generalizedAlpha.resetAccelerations = False
        t0 = time.perf_counter()
        if not mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha):
            raise RuntimeError("Exudyn generalized-alpha run failed")
        wall = time.perf_counter() - t0
        data = [np.array(mbs.GetSensorStoredData(s)) for s in sensors]
    finally:
        exu.config.printToConsole = console
        workdir.cleanup()

    t = data[0][:, 0]
    if len(t) != n_steps + 1 or abs(t[-1] - n_steps * h) > 1e-9:
        raise RuntimeError(f"unexpected sensor time grid ({len(t)} samples)")
    pB, pM, pC = (d[:, 1:3] for d in data)
    dmid = np.empty(len(t))
    err = 0.0
    for j, tt in enumerate(t):
        phi = crank_angle(float(tt), drive, T_ramp)[0]
        B, C, phi2, _ = rigid_state(phi)
        dmid[j] = -math.sin(phi2) * (pM[j, 0] - 0.5 * (B[0] + C[0])) + math.cos(phi2) * (pM[j, 1] - 0.5 * (B[1] + C[1]))
        err = max(err, float(np.abs(pB[j] - B).max()), abs(float(pC[j, 1])))
    n_out = int(round(t_end / output_dt))
    instants = np.round(np.arange(1, n_out + 1) * output_dt, 10)
    idx = [int(np.argmin(np.abs(t - ti_))) for ti_ in instants]
    if max(abs(t[i] - ti_) for i, ti_ in zip(idx, instants)) > 1e-9 + 0.5 * h:
        raise RuntimeError("output instants not available in the sensor data")
    return {"t": t, "instants": instants, "measure": np.abs(dmid[idx]), "dmid": dmid,
            "x_slider": pC[:, 0], "rod_angle": np.arctan2(pC[:, 1] - pB[:, 1], pC[:, 0] - pB[:, 0]),
            "constraint_error_max": err, "wall_time_s": wall, "n_coordinates": n_ode2}


def _problem_drive_keys(params: dict):
    """The problem file's drive options: (drive key, ramp-time key), or None if it has no ``drive``."""
    if "drive" not in params:
        return None
    for key in ("T_ramp", "t_ramp", "T_run_up", "T"):
        if key in params:
            return "drive", key
    raise RuntimeError(f"problems/slider_crank.py: PARAMS has 'drive' but no known ramp-time key "
                       f"(T_ramp, t_ramp, T_run_up, T); its keys are {sorted(params)}")


def casmbs_run(design_m, n_sub=2, drive="constant", T_ramp=0.05, **sets):
    """casmbs (problems/slider_crank.py, fast stepper): max measure (m), its time (s), and the slider
    position (m) and rod angle (rad) at the end of the horizon. ``sets``: PARAMS overrides.

    Drive ``ramp``: through the problem file's own drive option when it has one (PARAMS ``drive``);
    otherwise :func:`_casmbs_ramp_standin`."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module
    from casmbs.design.responses import constraint_values, output_histories, simulator_for

    mod = load_problem_module(str(root / "problems" / "slider_crank.py"))
    design_m = list(design_m)
    keys = _problem_drive_keys(mod.PARAMS)
    if drive == "constant" and keys is not None:
        sets = {**sets, keys[0]: "constant"}          # the test set's drive (the problem's default is the run-up)
    if drive != "constant":
        if keys is None:
            return _casmbs_ramp_standin(mod, design_m, n_sub, T_ramp, **sets)
        sets = {**sets, keys[0]: drive, keys[1]: T_ramp, "start": "static"}
    problem = mod.build(n_design=len(design_m), n_sub=n_sub, **sets)
    traj = simulator_for(problem, "mid_deflection").run(np.asarray(design_m, float))
    inst, vals = constraint_values(problem, "mid_deflection", traj)
    H = output_histories(problem, traj)
    j = int(np.argmax(vals))
    return {"max": float(vals[j]), "t_max": float(inst[j]), "x_slider": float(H["x_slider"][-1]),
            "rod_angle": float(H["rod_angle"][-1]), "t_end": float(traj.t[-1]), "source": "problem file"}


def _casmbs_ramp_standin(mod, design_m, n_sub, T_ramp, **sets):
    """casmbs with the ramp drive while problems/slider_crank.py has none: its model (built by the
    problem file), the two prescribed-position rows of the crank pin B replaced by the ramp's
    B(t) = r (cos phi(t), sin phi(t)), simulated from static equilibrium; the measure is computed
    here with the closed-form rigid reference of :func:`rigid_state` (as for Exudyn)."""
    import casadi as ca
    from dataclasses import replace
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    problem = mod.build(n_design=len(design_m), n_sub=n_sub, **sets)
    p, model = problem.params, problem.model
    r, w, T = p["crank_length"], p["omega"], float(T_ramp)

    def phi(t):
        run_up = w * (t * t / (2 * T) + T / (4 * math.pi ** 2) * (ca.cos(2 * math.pi * t / T) - 1))
        return ca.if_else(t < T, run_up, w * (t - T / 2))

    fun = {"crank pin B.x": lambda t: r * ca.cos(phi(t)), "crank pin B.y": lambda t: r * ca.sin(phi(t))}
    if sorted(c.name for c in model.constraints if c.name in fun) != sorted(fun):
        raise RuntimeError(f"problems/slider_crank.py: expected the joints {sorted(fun)} of the crank pin")
    model.constraints[:] = [replace(c, function=fun[c.name]) if c.name in fun else c for c in model.constraints]
    sim = Simulator(assemble(model), problem.time_grid(p["t_end"]), problem.rho_inf, "static", compile=False)
    traj = sim.run(np.asarray(design_m, float))
    n_el = len(design_m) * n_sub
    iB, iM, iC = (model.node_dofs(f"R_{k}") for k in (0, n_el // 2, n_el))
    dmid = np.empty(len(traj.t))
    for j, (q, t) in enumerate(zip(traj.q, traj.t)):
        B, C, phi2, _ = rigid_state(crank_angle(float(t), "ramp", T)[0])
        dmid[j] = (-math.sin(phi2) * (q[iM[0]] - 0.5 * (B[0] + C[0]))
                   + math.cos(phi2) * (q[iM[1]] - 0.5 * (B[1] + C[1])))
    inst = np.asarray(problem.formulations["mid_deflection"].instants)
    idx = [int(np.argmin(np.abs(traj.t - ti))) for ti in inst]
    vals = np.abs(dmid[idx])
    j = int(np.argmax(vals))
    q = traj.q[-1]
    return {"max": float(vals[j]), "t_max": float(inst[j]), "x_slider": float(q[iC[0]]),
            "rod_angle": float(math.atan2(q[iC[1]] - q[iB[1]], q[iC[0]] - q[iB[0]])),
            "t_end": float(traj.t[-1]), "source": "stand-in"}


def _reference() -> dict:
    """REFERENCE of problems/slider_crank.py (the IVP test set's values at t = 0.1 s)."""
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from casmbs.design.problem import load_problem_module

    return load_problem_module(str(root / "problems" / "slider_crank.py")).REFERENCE


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", choices=DRIVES, default="constant")
    ap.add_argument("--T-ramp", type=float, default=0.05, help="run-up time T of the ramp drive (s)")
    ap.add_argument("--n-sub", default="2,4", help="meshes to compare (elements per design element)")
    ap.add_argument("--h", type=float, default=5e-5, help="time step (s)")
    ap.add_argument("--t-end", type=float, default=0.1, help="horizon (s)")
    ap.add_argument("--exudyn-only", action="store_true", help="no casmbs runs (e.g. a drive casmbs lacks)")
    args = ap.parse_args(argv)
    designs = {"start 8 mm": [0.008, 0.008], "all 11 mm": [0.011, 0.011], "uneven 12/9/7": [0.012, 0.009, 0.007]}
    meshes = [int(x) for x in args.n_sub.split(",")]
    run = dict(h=args.h, t_end=args.t_end)
    print(f"drive {args.drive}" + (f", T = {args.T_ramp} s" if args.drive == "ramp" else "")
          + f", h = {args.h} s, horizon {args.t_end} s")
    print(f"{'design':<14} {'n_sub':>5} {'casmbs max':>11} {'at t':>6} {'Exudyn max':>11} {'at t':>6} "
          f"{'rel diff':>9} | {'x_slider(t_end) casmbs / Exudyn [m]':>37} | {'rod angle(t_end) casmbs / Exudyn [rad]':>40}")
    print(f"{'':<14} {'':>5} {'[mm]':>11} {'[s]':>6} {'[mm]':>11} {'[s]':>6}")
    worst = 0.0
    for name, d in designs.items():
        ns_list = [ns for ns in meshes if (len(d) * ns) % 2 == 0]
        for ns in ns_list:
            r = simulate_exudyn(d, n_sub=ns, drive=args.drive, T_ramp=args.T_ramp, **run)
            j = int(np.argmax(r["measure"]))
            e, te = float(r["measure"][j]), float(r["instants"][j])
            xe, ae = float(r["x_slider"][-1]), float(r["rod_angle"][-1])
            if args.exudyn_only:
                print(f"{name:<14} {ns:>5} {'-':>11} {'-':>6} {e * 1e3:11.5f} {te:6.3f} {'-':>9} | "
                      f"{'-':>18} {xe:18.10f} | {'-':>20} {ae:19.10f}", flush=True)
                continue
            c = casmbs_run(d, n_sub=ns, drive=args.drive, T_ramp=args.T_ramp, **run)
            rel = (c["max"] - e) / e
            worst = max(worst, abs(rel))
            print(f"{name:<14} {ns:>5} {c['max'] * 1e3:11.5f} {c['t_max']:6.3f} {e * 1e3:11.5f} {te:6.3f} "
                  f"{100 * rel:8.3f}% | {c['x_slider']:18.10f} {xe:18.10f} | {c['rod_angle']:20.10f} {ae:19.10f}",
                  flush=True)
    if args.drive == "constant" and abs(args.t_end - 0.1) < 1e-12:
        ref = _reference()
        for ns in meshes:
            r = simulate_exudyn(designs["start 8 mm"], n_sub=ns, **run)
            print(f"IVP test set at t = 0.1 s, 8 mm, n_sub = {ns}: Exudyn - reference: rod angle "
                  f"{r['rod_angle'][-1] - ref['phi2_rad']:+.2e} rad, slider {r['x_slider'][-1] - ref['x3_m']:+.2e} m "
                  f"(problem tolerance {ref['tolerance']['phi2_rad']:.0e})")
    if args.exudyn_only:
        return 0
    print(f"largest relative difference of the max measure {100 * worst:.3f} % (target 1 %)")
    return 0 if worst <= 0.01 else 1


if __name__ == "__main__":
    sys.exit(main())
