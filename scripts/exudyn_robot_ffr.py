r"""The FFR robot (problems/robot_ffr.py) against Exudyn's FFRF bodies (``ObjectFFRFreducedOrder``).

    python scripts/exudyn_robot_ffr.py [--modes 2,4,10] [--design "T1 EQSL"] [--t-end 0.66] [--plot FILE]

Optional benchmark dependency: ``pip install exudyn`` (tested with exudyn 1.13.6); only
:func:`simulate_exudyn_ffr` needs it.

What is exported, what Exudyn does itself
-----------------------------------------
Route (b) of issue 30: each link's *own* casmbs linear FE model (the body-frame mass and stiffness
matrices ``M``, ``K`` of :func:`casmbs.fem.modal_reduction.full_matrices`, point masses included, and
its Craig-Bampton basis ``Phi`` of :func:`casmbs.fem.ffr.reduce`, computed at the simulated design) is
handed to Exudyn's ``FEMinterface``; Exudyn computes its own invariants
(``ObjectFFRFreducedOrderInterface``: Zwoelfer and Gerstmayr's nodal-based FFRF), its own quadratic-velocity
terms, gravity (``LoadMassProportional``), joints (``MarkerSuperElementPosition`` at the interface node),
static equilibrium and generalized-alpha. So the check covers casmbs's FFR equations of motion, its
joints on virtual nodes and its integrator, not the reduction (the basis is the same numbers).

The reduction is checked as well, on the same exported mesh (route (a) without a mesher: Exudyn's
FEMinterface has no beam element and no NETGEN here): Exudyn's own ``ComputeHurtyCraigBamptonModes``
(:func:`exudyn_basis`) gives the fixed-interface eigenvalues and a basis whose span holds casmbs's
(:func:`reduction_check`), and the robot is run again with Exudyn's modes. What is not checked here: the
beam element matrices themselves (tests/test_beam_element.py, and the FFR robot against the nonlinear-FE
robot, the last columns of the table).

Exudyn's FFRF wants position-only mesh nodes (3 translations each), while a beam node has
``(u_x, u_y, phi)``. Each beam node ``i`` is therefore two mesh points ``X_i +- a e_y`` (body frame) moving
with the linearized section: the map ``T`` (6 x 3 per node) and its orthogonal left inverse ``L``::

    p_+ = (u_x - a phi, u_y, 0),  p_- = (u_x + a phi, u_y, 0);   u_x = (x_+ + x_-)/2, u_y = (y_+ + y_-)/2,
                                                                   phi = (x_- - x_+)/(2 a)
    Psi = T Phi,   M_p = L^T M L + M_z,   K_p = L^T K L

``T`` reproduces the planar rigid motions (a translation, and a small rotation about z maps to
``(omega x X_i, omega)``), so the rigid invariants (mass, centre of mass, ``I_zz``) and the couplings with
rigid motion (``St``, ``c2``, ``s_r``) are casmbs's exactly, and ``Psi^T M_p Psi = M_ff``,
``Psi^T K_p Psi = K_ff``. ``M_z``: half of each node's lumped (row-sum) mass on each point's z
coordinate, so that Exudyn's translational mass is ``m I_3``; z and the out-of-plane rotations are held by
the joints. The one difference of formulation: Exudyn's terms quadratic in the deformation (the
centrifugal ``theta'^2 q^T M_t q``, the Coriolis ``G``, and ``c_1``) rotate the *nodal* displacements and
apply ``M`` to them, casmbs integrates the rotated displacement *field* (:mod:`casmbs.fem.modal_reduction`);
both are the same continuum, and these terms are of order ``theta'^2 / omega_1^2 ~ 1e-4`` of the elastic
forces here. The offset ``a`` drops out (``--offset``).

Joints, as problems/robot_ffr.py and scripts/exudyn_robot.py: the frame of each link is its root node
(a ``NodeRigidBodyRxyz``; the Craig-Bampton modes vanish there); link 1's frame pinned at the origin, its
z angle prescribed ``phi1(t)``; link 2's frame tied to link 1's end node (the mean of its two points) by a
spherical joint, its absolute z angle prescribed ``phi2(t)`` (hinge A driven relative to the ground);
the out-of-plane angles held at 0. Static equilibrium at t = 0 with the angles frozen, then
generalized-alpha (index 3, h, rho_inf = 0.5). Deflections against the ideal rigid robot, Eq. (22)
``sqrt(dyA^2 + dytip^2)`` and Eq. (23) ``sqrt(dxtip^2 + dytip^2)`` at every step.

Prints a Markdown table: per mode count the maxima (mm) of the casmbs FFR robot, the Exudyn FFRF robot and
the nonlinear-FE robot (problems/robot_2dof.py, n_sub 1, as scripts/bench_ffr.py), and the largest
differences relative to the nonlinear-FE maximum.

Measured (full horizons, h = 5e-4 s, n_sub 4, the basis at the design; ``--design "T1 EQSL"`` and
``"T2 EQSL"``): casmbs FFR against Exudyn FFRF 3.2e-6 (Eq. 22) and 2.8e-6 (Eq. 23) at the Table 1 EQSL
design, 1.2e-6 and 2.1e-6 at the Table 2 EQSL design, for 2, 4 and 10 modes per link; 3.1e-6 (Table 1)
and 1.4e-6 / 2.1e-6 (Table 2) with Exudyn's own Craig-Bampton modes, whose eigenvalues agree with casmbs's
to 3e-12 and whose span holds casmbs's basis to 1.2e-13. The residual is second order in the element
length (3.56e-6, 8.98e-7, 2.32e-7 at n_sub 2, 4, 8; 0.2 s, h = 2 ms), independent of h (the two integrators
agree) and of ``a``: the difference of formulation above. Both FFR models are 0.29-0.30 % (Eq. 22) and
0.14-0.17 % (Eq. 23) from the nonlinear FE at the Table 1 design (docs/ffr.md: the FFR's linear elastic
kinematics).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from exudyn_setup import quiet_settings

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "scripts"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from exudyn_robot import GRAVITY, L_LINK, NEWTON_TOL, ideal_tip, rigid_angles, start_angles  # noqa: E402

DESIGNS = {   # paper Tables 1 and 2, mm (problems/robot_2dof.py REFERENCE)
    "T1 EQSL": [45.40, 32.76, 37.99, 26.83],
    "T2 EQSL": [47.88, 34.51, 42.11, 30.08],
}
OFFSET = 0.01   # m, a: the two mesh points of a beam node at +-a across the link (drops out)


# ---------------------------------------------------------------------------------------------- export
def point_map(n_nodes: int, a: float) -> tuple:
    """``(T, L)``: beam dofs (3 per node) -> point coordinates (6 per node: x, y, z of p_+, then p_-) and
    the orthogonal left inverse (module docstring); ``L T = I``."""
    Tn = np.array([[1, 0, -a], [0, 1, 0], [0, 0, 0], [1, 0, a], [0, 1, 0], [0, 0, 0]], float)
    Tf = np.kron(np.eye(n_nodes), Tn)
    return Tf, np.linalg.solve(Tf.T @ Tf, Tf.T)


def link_export(model, body, design, a: float = OFFSET) -> dict:
    """One FFR body of ``model`` as Exudyn FEM data at ``design`` (m), with the basis computed there.

    Returns ``points`` (2n, 3) body frame [m], ``M``, ``K`` (6n, 6n) [kg, N/m], ``Psi`` (6n, n_q),
    ``frame`` (x, y, theta) of the frame node [m, m, rad], ``names`` the beam nodes (point 2i, 2i+1 = node i),
    ``interface`` their indices, ``lumped`` (n,) and ``mass`` [kg], ``omega`` the basis's fixed-interface
    circular frequencies [rad/s], ``a`` [m]."""
    from casmbs.fem import ffr, modal_reduction

    props = [{k: float(v) for k, v in p.items()} for p in model.ffr_props(body, design)]
    mesh = ffr.body_mesh(body)
    K, M = modal_reduction.full_matrices(mesh, props)
    basis = ffr.reduce(body, props)
    n = len(mesh.node_names)
    Tf, Lf = point_map(n, a)
    Mz = np.zeros(6 * n)
    lumped = M[0::3, 0::3].sum(axis=1)          # x row sums (axial for these straight links): > 0
    Mz[2::6] = Mz[5::6] = 0.5 * lumped
    points = np.zeros((2 * n, 3))
    points[0::2, :2] = mesh.u0 + [0.0, a]
    points[1::2, :2] = mesh.u0 - [0.0, a]
    geo = {nd[0]: nd for nd in body.nodes}[body.frame_node]
    interface = [mesh.node_names.index(nd) for nd in body.interface]
    return {"points": points, "M": Lf.T @ M @ Lf + np.diag(Mz), "K": Lf.T @ K @ Lf, "Psi": Tf @ basis.Phi,
            "frame": tuple(float(v) for v in geo[1:]), "names": mesh.node_names, "mass": float(lumped.sum()),
            "lumped": lumped, "interface": interface, "omega": np.asarray(basis.omega), "a": a}


def exudyn_basis(data: dict, modes: int) -> dict:
    """``data`` of :func:`link_export` with Exudyn's own Craig-Bampton basis (route (a) on the exported mesh):
    ``FEMinterface.ComputeHurtyCraigBamptonModes`` with a static mode per coordinate of the interface points
    (``allBoundaryNodes``) and ``modes`` fixed-interface eigenmodes; the frame node's static modes dropped
    (the frame holds it, as casmbs's basis does).

    Exudyn needs ``K_ii`` regular, so the directions that the beam does not define (z, and the stretch
    ``y_+ - y_-`` of each point pair) get a stiffness ``K_c`` (their eigenvalues 100 x the largest kept, so
    none is among the modes kept, which :func:`reduction_check` confirms) and the stretch a mass (``m_i / 2``
    on the unit stretch, ``m_i`` the node's lumped mass: massless, that stiff coordinate made Newton stall in
    some runs). The end node's 6 static modes span casmbs's 3 and 3 stiff coordinates of those directions,
    which stay ~ 0; the stretch's mass adds terms of order ``m a^2 phi^2 theta'^2`` (the SMALL robot: 3.48e-6
    from casmbs at a = 1 cm, 3.56e-6 at 1 mm, against 3.56e-6 with casmbs's basis).
    Adds ``eigenvalues`` [rad^2/s^2] (Exudyn's)."""
    from exudyn.FEM import FEMinterface, HCBstaticModeSelection
    from scipy.sparse import csr_matrix

    n = len(data["names"])
    m = np.asarray(data["lumped"])
    # the complement's eigenvalue lam_c on every node: 100 x the largest kept (so none of its modes is among
    # the lowest), and at least 100 x the stiffest translational K_ii / m_i
    lam_c = 1e2 * max(float(np.max(np.asarray(data["omega"]) ** 2, initial=0.0)),
                      float(np.abs(np.diag(data["K"])[1::3]).max() / m.min()))
    stretch = np.zeros((6 * n, n))
    for i in range(n):
        stretch[6 * i + 1, i], stretch[6 * i + 4, i] = 1.0, -1.0
    z = np.zeros(6 * n)
    z[2::6] = z[5::6] = 0.5 * m                                    # the z masses of link_export
    # the stretch s_i = e_y+ - e_y- with M_s = m_i s s^T / 4 and K_c = lam_c M_s: s^T K_c s / s^T M_s s = lam_c
    K = data["K"] + lam_c * (0.25 * stretch @ np.diag(m) @ stretch.T + np.diag(z))
    M = data["M"] + 0.25 * stretch @ np.diag(m) @ stretch.T
    fem = FEMinterface()
    fem.nodes = {"Position": data["points"]}
    fem.massMatrix, fem.stiffnessMatrix = csr_matrix(M), csr_matrix(K)
    fem.ComputeHurtyCraigBamptonModes(boundaryNodesList=[[2 * i, 2 * i + 1] for i in data["interface"]],
                                      nEigenModes=modes, useSparseSolver=True,
                                      computationMode=HCBstaticModeSelection.allBoundaryNodes)
    return {**data, "M": M, "K": K, "Psi": np.asarray(fem.modeBasis["matrix"])[:, 6:],
            "eigenvalues": np.asarray(fem.eigenValues, float)}


# ---------------------------------------------------------------------------------------------- Exudyn
def _rot_z(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def simulate_exudyn_ffr(links: list, h: float = 5e-4, t_end: float = 0.66, rho_inf: float = 0.5) -> dict:
    """The robot of :func:`link_export` data ``links`` (link 1, link 2) in Exudyn (module docstring).

    Returns ``t`` (N,), ``hinge_a``, ``tip`` (N, 2) [m], ``eq22``, ``eq23`` (N,) [m] at every step,
    ``hinge_a_static`` / ``tip_static`` [m], ``rotation_error_max`` [rad] (achieved minus prescribed frame
    angles). Raises RuntimeError naming the solver that failed, with Exudyn's last messages."""
    try:
        import exudyn as exu
        import exudyn.itemInterface as eii
        from exudyn.FEM import FEMinterface, ObjectFFRFreducedOrderInterface
        from scipy.sparse import csr_matrix
    except ImportError as exc:  # pragma: no cover - depends on environment
        raise ImportError("simulate_exudyn_ffr needs the optional benchmark dependency 'exudyn' "
                          "(install it with: pip install exudyn)") from exc

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    state = {"static": True}
    phi0 = start_angles()

    def angle(t, which):
        return phi0[which] if state["static"] else rigid_angles(t)[which]

    bodies = []
    for data in links:
        fem = FEMinterface()
        fem.nodes = {"Position": data["points"]}
        fem.massMatrix = csr_matrix(data["M"])
        fem.stiffnessMatrix = csr_matrix(data["K"])
        fem.modeBasis = {"matrix": data["Psi"], "type": "HCBmodes"}
        cms = ObjectFFRFreducedOrderInterface(fem, rigidBodyNodeType="NodeType.RotationRxyz",
                                              roundMassMatrix=0.0, roundStiffnessMatrix=0.0)
        x, y, th = data["frame"]
        obj = cms.AddObjectFFRFreducedOrder(mbs, positionRef=[x, y, 0.0], rotationMatrixRef=_rot_z(th),
                                            gravity=[0.0, -GRAVITY, 0.0])
        bodies.append((cms, obj, data))

    ground = mbs.AddNode(eii.NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    m_ground = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))

    def hold(node, coordinate, which=None, ref=0.0):
        """Coordinate ``coordinate`` of ``node`` held at 0, or (``which``) following angle ``which`` - ref."""
        marker = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=node, coordinate=coordinate))
        kw = {}
        if which is not None:
            kw["offsetUserFunction"] = lambda mbs_, t, itemNumber, lOffset: angle(t, which) - ref
        mbs.AddObject(eii.ObjectConnectorCoordinate(markerNumbers=[m_ground, marker], **kw))

    def node_marker(body, i):
        """The beam node ``i`` of a link: the mean of its two mesh points."""
        return mbs.AddMarker(eii.MarkerSuperElementPosition(bodyNumber=body[1]["oFFRFreducedOrder"],
                                                            meshNodeNumbers=[2 * i, 2 * i + 1],
                                                            weightingFactors=[0.5, 0.5]))

    n1 = bodies[0][1]["nRigidBody"]
    n2 = bodies[1][1]["nRigidBody"]
    for c in range(5):                        # base pin: x, y, z, and the out-of-plane angles
        hold(n1, c)
    hold(n1, 5, 0, phi0[0])                   # theta1(t)
    end1 = len(bodies[0][2]["names"]) - 1
    m_root2 = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=n2))
    mbs.AddObject(eii.ObjectJointSpherical(markerNumbers=[node_marker(bodies[0], end1), m_root2]))
    hold(n2, 3)
    hold(n2, 4)
    hold(n2, 5, 1, phi0[1])                   # link 2's absolute angle (hinge A driven from the ground)

    def sensor(body, i):
        return [mbs.AddSensor(eii.SensorSuperElement(bodyNumber=body[1]["oFFRFreducedOrder"], meshNodeNumber=k,
                                                     storeInternal=True, writeToFile=False,
                                                     outputVariableType=exu.OutputVariableType.Position))
                for k in (2 * i, 2 * i + 1)]

    s_hinge = sensor(bodies[0], end1)
    s_tip = sensor(bodies[1], len(bodies[1][2]["names"]) - 1)
    s_rot = [mbs.AddSensor(eii.SensorNode(nodeNumber=n, storeInternal=True, writeToFile=False,
                                          outputVariableType=exu.OutputVariableType.Coordinates)) for n in (n1, n2)]
    mbs.Assemble()

    with tempfile.TemporaryDirectory(prefix="exudyn_robot_ffr_") as tmp:
        ss = _settings(exu, tmp, h)
        ss.staticSolver.numberOfLoadSteps = 1
        ss.staticSolver.newton.relativeTolerance = NEWTON_TOL["static_rel"]
        ss.staticSolver.newton.absoluteTolerance = NEWTON_TOL["static_abs"]
        ss.solution.sensors.active = False
        _quiet(exu, tmp, lambda: mbs.SolveStatic(ss, updateInitialValues=True), "static equilibrium")
        mbs.systemData.SetODE2Coordinates_t(coordinates=np.zeros(mbs.systemData.ODE2Size()),
                                            configuration=exu.ConfigurationType.Initial)
        statics = {}
        for key, (s_a, s_b) in (("hinge_a_static", s_hinge), ("tip_static", s_tip)):
            statics[key] = 0.5 * (np.asarray(mbs.GetSensorValues(s_a)) + np.asarray(mbs.GetSensorValues(s_b)))[:2]

        ss = _settings(exu, tmp, h)
        ti = ss.timeIntegration
        n_steps = int(round(t_end / h))
        ti.startTime, ti.endTime, ti.numberOfSteps = 0.0, n_steps * h, n_steps
        ti.adaptiveStep = False
        ti.generalizedAlpha.spectralRadius = rho_inf
        ti.generalizedAlpha.useIndex2Constraints = False
        ti.generalizedAlpha.useNewmark = False
        ti.generalizedAlpha.computeInitialAccelerations = True
        ti.newton.relativeTolerance = NEWTON_TOL["dyn_rel"]
        ti.newton.absoluteTolerance = NEWTON_TOL["dyn_abs"]
        state["static"] = False
        _quiet(exu, tmp, lambda: mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha),
               "generalized-alpha run")

    def mean(pair):
        a, b = (np.asarray(mbs.GetSensorStoredData(s)) for s in pair)
        return a[:, 0], 0.5 * (a[:, 1:3] + b[:, 1:3])

    t, hinge_a = mean(s_hinge)
    _, tip = mean(s_tip)
    if len(t) != n_steps + 1:
        raise RuntimeError(f"Exudyn stored {len(t)} samples, expected {n_steps + 1} (a step was cut?)")
    phi = np.array([rigid_angles(tk) for tk in t])
    rot = [np.asarray(mbs.GetSensorStoredData(s))[:, 6] + p0 for s, p0 in zip(s_rot, phi0)]
    dA = hinge_a - L_LINK * np.column_stack([np.cos(phi[:, 0]), np.sin(phi[:, 0])])
    dT = tip - ideal_tip(t)
    return {"t": t, "hinge_a": hinge_a, "tip": tip, **statics,
            "eq22": np.hypot(dA[:, 1], dT[:, 1]), "eq23": np.hypot(dT[:, 0], dT[:, 1]),
            "rotation_error_max": float(max(np.abs(r - phi[:, k]).max() for k, r in enumerate(rot)))}


def _settings(exu, tmp: str, h: float):
    # verbose 1 goes into the temporary log (_quiet): a failure reports Newton's messages
    return quiet_settings(exu, tmp, h, verbose=1)


def _quiet(exu, tmp: str, run, what: str) -> None:
    """Run an Exudyn solver with its console output in a temporary log; a failure raises with its tail."""
    log = os.path.join(tmp, "exudyn_console.txt")
    cfg = exu.config
    saved, saved_dir = cfg.printToConsole, cfg.outputDirectory
    cfg.printToConsole, cfg.outputDirectory = False, ""
    exu.SetWriteToFile(filename=log, flagWriteToFile=True, flagAppend=True, flagFlushAlways=True)
    err = None
    try:
        ok = run()
    except Exception as exc:  # exudyn.SolverError and friends
        ok, err = False, exc
    finally:
        exu.SetWriteToFile("", False)
        cfg.printToConsole, cfg.outputDirectory = saved, saved_dir
    if not ok:
        tail = open(log, errors="replace").read()[-3000:] if os.path.exists(log) else ""
        raise RuntimeError(f"Exudyn {what} failed: {err}\n{tail}") from err


# ---------------------------------------------------------------------------------------------- casmbs
def _load(name: str):
    from casmbs.design.problem import load_problem_module

    return load_problem_module(str(ROOT / "problems" / f"{name}.py"))


def ffr_problem(design_mm, modes: int, n_sub: int = 4, h: float = 5e-4, t_end: float = 0.66):
    """problems/robot_ffr.py with the basis at ``design_mm`` and both formulations on [0, t_end]."""
    return _load("robot_ffr").build(n_sub=n_sub, modes=modes, basis_mm=tuple(design_mm), h=h,
                                    eq22_t_end=t_end, eq23_t_end=t_end)


def casmbs_histories(problem, design_mm) -> dict:
    """``t`` and the Eq. (22) / (23) measures [m] at every step of ``problem`` (robot_ffr or robot_2dof)."""
    from casmbs.design.responses import measure_history
    from casmbs.dynamics.simulate import Simulator
    from casmbs.fem.assembly import assemble

    form = problem.formulation("eq22")
    sim = Simulator(assemble(problem.model), problem.time_grid(form.t_end), problem.rho_inf, problem.start)
    traj = sim.run(np.asarray(design_mm, float) * 1e-3)
    if not traj.stats.get("success", True):
        raise RuntimeError(f"casmbs simulation of {problem.name} failed: {traj.stats}")
    return {"t": np.asarray(traj.t), **{f: measure_history(problem, f, traj) for f in ("eq22", "eq23")}}


def exudyn_for(problem, design_mm, t_end: float, a: float = OFFSET, basis: str = "casmbs") -> dict:
    """The Exudyn FFRF robot of ``problem``'s FFR links (their casmbs FE data at ``design_mm``), with
    casmbs's Craig-Bampton basis (``basis="casmbs"``) or Exudyn's of the same mesh (``"exudyn"``,
    :func:`exudyn_basis`); adds ``reduction``: per link the largest relative difference of the fixed-interface
    eigenvalues and the part of casmbs's basis outside the span of Exudyn's (``"exudyn"`` only)."""
    if basis not in ("casmbs", "exudyn"):
        raise ValueError(f"basis: 'casmbs' or 'exudyn', got {basis!r}")
    d = np.asarray(design_mm, float) * 1e-3
    links = [link_export(problem.model, b, d, a) for b in problem.model.ffr_bodies]
    checks = []
    if basis == "exudyn":
        own = [exudyn_basis(data, int(problem.params["modes"])) for data in links]
        checks = [reduction_check(data, mine) for data, mine in zip(links, own)]
        links = own
    return {**simulate_exudyn_ffr(links, problem.h, t_end, problem.rho_inf), "reduction": checks}


def reduction_check(data: dict, exu_data: dict) -> dict:
    """casmbs's reduction against Exudyn's (:func:`exudyn_basis`) of one link: ``eigenvalues`` the largest
    |omega_E^2 - omega_c^2| / max omega_c^2, ``span`` ||(I - Q Q^T) T Phi|| / ||T Phi|| (Q an orthonormal
    basis of Exudyn's modes)."""
    lam = np.asarray(data["omega"]) ** 2
    eig = float(np.abs(np.sort(exu_data["eigenvalues"]) - lam).max() / lam.max()) if lam.size else 0.0
    Q, _ = np.linalg.qr(exu_data["Psi"])
    P = data["Psi"]
    return {"eigenvalues": eig, "span": float(np.linalg.norm(P - Q @ (Q.T @ P)) / np.linalg.norm(P))}


def rel_diff(a: np.ndarray, b: np.ndarray, ref: np.ndarray) -> float:
    """max_n |a_n - b_n| / max_n ref_n."""
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.asarray(ref).max())


def fe_problem(h: float = 5e-4, t_end: float = 0.66, n_sub: int = 1):
    """The nonlinear-FE robot (problems/robot_2dof.py; n_sub 1 as scripts/bench_ffr.py) on [0, t_end]."""
    return _load("robot_2dof").build(n_sub=n_sub, h=h, eq22_t_end=t_end, eq23_t_end=t_end)


#: the horizons of the paper's measures [s] (robot-benchmark.md)
HORIZONS = {"eq22": 0.66, "eq23": 0.5}


def compare(design_mm, modes: list, n_sub: int = 4, h: float = 5e-4, t_end: float = 0.66,
            a: float = OFFSET, exudyn_reduction: bool = True) -> list:
    """Per mode count and formulation: the maxima [m] of casmbs's FFR robot (``ffr``), Exudyn's FFRF robot
    with casmbs's basis (``exudyn``) and with Exudyn's own Craig-Bampton basis (``exudyn_cb``, when
    ``exudyn_reduction``), and the nonlinear-FE robot (``fe``), their histories and the relative differences
    ``max_n |a_n - b_n| / max_n fe_n``, each measure on its paper horizon cut to ``t_end``.
    ValueError naming the input before anything is built: 4 diameters > 0 mm, mode counts >= 0."""
    design_mm = [float(x) for x in design_mm]
    if len(design_mm) != 4 or not all(math.isfinite(x) and x > 0 for x in design_mm):
        raise ValueError(f"design: 4 outer diameters > 0 mm expected, got {design_mm}")
    for k in modes:
        if not (isinstance(k, int) and k >= 0):
            raise ValueError(f"modes: integers >= 0 expected, got {k!r}")
    problems = {k: ffr_problem(design_mm, k, n_sub, h, t_end) for k in modes}   # validates the bodies: cheap
    fe = casmbs_histories(fe_problem(h, t_end), design_mm)
    rows = []
    for k, p in problems.items():
        runs = {"ffr": casmbs_histories(p, design_mm), "exudyn": exudyn_for(p, design_mm, t_end, a)}
        if exudyn_reduction:
            runs["exudyn_cb"] = exudyn_for(p, design_mm, t_end, a, basis="exudyn")
        for name, run in runs.items():
            if len(run["t"]) != len(fe["t"]) or np.abs(run["t"] - fe["t"]).max() > 1e-9:
                raise RuntimeError(f"the time grid of {name} differs from the nonlinear FE robot's")
        for form, horizon in HORIZONS.items():
            on = fe["t"] <= min(horizon, t_end) + 1e-9
            row = {"modes": k, "formulation": form, "t": fe["t"][on], "fe": fe[form][on], "n_dof": p.model.n_dof,
                   "reduction": runs.get("exudyn_cb", {}).get("reduction", [])}
            for name, run in runs.items():
                row[name] = run[form][on]
                row[f"{name}_vs_fe"] = rel_diff(row[name], row["fe"], row["fe"])
                if name != "ffr":
                    row[f"ffr_vs_{name}"] = rel_diff(row["ffr"], row[name], row["fe"])
            rows.append(row)
    return rows


def table(rows: list) -> str:
    own = "exudyn_cb" in rows[0]
    head = ["formulation", "modes per link", "casmbs FFR max [mm]", "Exudyn FFRF max [mm]", "nonlinear FE max [mm]",
            "FFR - Exudyn", "FFR - FE", "Exudyn - FE"]
    if own:
        head += ["FFR - Exudyn (its own CB)", "CB eigenvalues, span (link 1; link 2)"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cells = [r["formulation"], str(r["modes"]), f"{r['ffr'].max() * 1e3:.5f}", f"{r['exudyn'].max() * 1e3:.5f}",
                 f"{r['fe'].max() * 1e3:.5f}", f"{r['ffr_vs_exudyn']:.2e}", f"{r['ffr_vs_fe']:.3%}",
                 f"{r['exudyn_vs_fe']:.3%}"]
        if own:
            cells += [f"{r['ffr_vs_exudyn_cb']:.2e}",
                      "; ".join(f"{c['eigenvalues']:.1e}, {c['span']:.1e}" for c in r["reduction"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(rows: list, path: str) -> None:
    """Per formulation the histories (left) and the differences from casmbs's FFR robot (right, log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    forms = list(dict.fromkeys(r["formulation"] for r in rows))
    fig, axes = plt.subplots(len(forms), 2, figsize=(12, 3.4 * len(forms)), squeeze=False)
    for (ax, dax), form in zip(axes, forms):
        sel = [r for r in rows if r["formulation"] == form]
        ax.plot(sel[0]["t"], sel[0]["fe"] * 1e3, "k-", lw=2, label="nonlinear FE")
        for r in sel:
            line, = ax.plot(r["t"], r["ffr"] * 1e3, "-", lw=1, label=f"casmbs FFR, {r['modes']} modes")
            ax.plot(r["t"], r["exudyn"] * 1e3, "--", color=line.get_color(), lw=1,
                    label=f"Exudyn FFRF, {r['modes']} modes")
            dax.semilogy(r["t"], np.abs(r["exudyn"] - r["ffr"]) * 1e3 + 1e-12, "-", color=line.get_color(), lw=1,
                         label=f"|Exudyn - casmbs|, {r['modes']} modes")
            dax.semilogy(r["t"], np.abs(r["fe"] - r["ffr"]) * 1e3 + 1e-12, ":", color=line.get_color(), lw=1,
                         label=f"|nonlinear FE - casmbs FFR|, {r['modes']} modes")
        ax.set(xlabel="t [s]", ylabel=f"{form} [mm]")
        dax.set(xlabel="t [s]", ylabel=f"{form} difference [mm]")
        ax.legend(fontsize=7)
        dax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="2,4,10", help="fixed-interface modes per link, comma separated")
    ap.add_argument("--design", default="T1 EQSL", help=f"one of {list(DESIGNS)} or four diameters in mm")
    ap.add_argument("--n-sub", type=int, default=4, help="frame elements per design element of each link")
    ap.add_argument("--h", type=float, default=5e-4, help="time step [s]")
    ap.add_argument("--t-end", type=float, default=0.66, help="end time [s]")
    ap.add_argument("--offset", type=float, default=OFFSET, help="a [m]: the two mesh points of a beam node")
    ap.add_argument("--plot", default="", help="save the histories to this image file")
    ap.add_argument("--no-exudyn-reduction", action="store_true",
                    help="skip the runs with Exudyn's own Craig-Bampton basis of the exported mesh")
    args = ap.parse_args(argv)
    from casmbs.errors import InputError

    try:
        design = DESIGNS.get(args.design) or [float(x) for x in args.design.split(",")]
        modes = [int(k) for k in args.modes.split(",")]
        rows = compare(design, modes, args.n_sub, args.h, args.t_end, args.offset,
                       not args.no_exudyn_reduction)
    except (RuntimeError, ValueError, InputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"design {design} mm, n_sub {args.n_sub}, h {args.h} s, to {args.t_end} s; differences: "
          f"max_n |a_n - b_n| / max_n FE_n")
    print(table(rows))
    if args.plot:
        plot(rows, args.plot)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
