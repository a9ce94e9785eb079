r"""System-level equivalent static loads: the whole mechanism, drives frozen, as one structure.

The paper's ESLs (:mod:`casmbs.methods.eqsl.per_body`, section 5.2) are derived body by body
in corotational frames, and the response constraint is mapped back to the inertial
frame by the chain of rotations of Eq. (24). That chain "does not hold when dealing
with complex mechanisms including closed-loops" (paper, section 5.2). This module
derives the ESLs of the whole mechanism at once instead, so that no mapping is
needed and the formulation's own measure is evaluated on the static response.

Structure of an instant. At each load-case instant t_n the mechanism with every
drive frozen at its value of t_n is a structure: all joints kept (loops stay
closed), ``Phi(q, t_n) = 0``. It has no rigid-body mode when the mechanism is
kinematically determined (``rank dPhi_r/dP = 3 n_bodies``, checked by
:func:`casmbs.dynamics.rigid.solve_rigid`): a rigid motion of the bodies that
satisfies the linearized joints of t_n is zero, so the constraint rows fix every
rigid dof and the saddle matrix below is regular.

Reference state and deformation (rigid-motion removal). The reference of t_n is
the rigid configuration of the mechanism at t_n, ``q_r(t_n)`` (from
:func:`~casmbs.dynamics.rigid.solve_rigid` with the model's own joints and drives,
beams undeformed; or the problem's own ``rigid_reference``, :meth:`DesignProblem.rigid_motion`,
where the model's joints have no rigid motion, as the tilted spatial four-bar's: that reference
misses the frozen joints, ``Phi(q_r, t_n) != 0``, and ``e_n`` below carries the misfit).
The deformation is the flexible configuration minus it::

    u_n = q_dyn(t_n) - q_r(t_n)                                       (m, rad; n_dof)

Nothing is projected: ``u_n`` contains no rigid-body mode of the frozen structure,
because the frozen structure has none; whatever part of ``u_n`` is a motion of a
body as a whole (the rocker turning about its pivot because the coupler bends) is
forced by the deformation of the others through the closed joints, which is a
deformation of the structure.

Tangent stiffness and ESLs (the system analogue of Eq. 15), ``d_it`` the design of
the cycle that simulated ``q_dyn``::

    K_t(q_l, d) = d g_int / d q  at  (q_l, d)                              (N/m, N, N m/rad)
    C_n = Phi_q(q_r(t_n), t_n),     e_n = C_n u_n
    g_eq(t_n) = K_t(q_l(t_n), d_it) u_n                                    (N, N m; n_dof)

from the same symbolic internal force as the simulation (``System.internal_force``,
the static subgraph). ``e_n`` is zero for joints linear in q (pins, revolutes,
welds, drives of rotation or translation, ground prismatic lines): then
``C_n u_n = Phi(q_dyn) - Phi(q_r) = 0`` to the simulation's tolerance; for a
non-linear joint it keeps the second-order remainder so that the reproduction below
stays exact. Stiffness state ``q_l(t_n)``, option ``stiffness``:

* ``"reference"`` (default): ``q_l = q_r(t_n)``, the undeformed rigid configuration
  of the instant. There ``g_int = 0`` (a rigid motion strains nothing), so ``K_t`` is
  the linear elastic stiffness of the mechanism in its rigid pose of t_n, the direct
  analogue of the per-body default (the undeformed reference of each clamped body)
  and of the paper's linear static response; it depends on the design only through
  the sections (EA, EI), not on the previous cycle's deformation.
* ``"dynamic"``: ``q_l = q_dyn(t_n)``, the simulated configuration of the cycle,
  adding the geometric stiffness of its stress state (frozen at the cycle's motion).

Static response of a load case (Eq. 20 with Lagrange rows; linear, like the paper's
EQSL)::

    [K_t(q_l, x)  C_n^T] [z_n  ]   [g_eq(t_n)]
    [C_n          0    ] [lam_n] = [e_n      ]

Reproduction: at ``x = d_it`` the solution is ``z_n = u_n``, ``lam_n = 0`` (to
round-off), so the static response ``q_r(t_n) + z_n`` equals the simulated
configuration ``q_dyn(t_n)``, and any measure ``c(q, t_n)`` of the formulation
evaluated on it equals the dynamic value (:func:`static_response`,
:func:`reproduction_error`). The response constraint of the static problem is the
formulation's measure itself, evaluated on ``q_r(t_n) + z_n``: no Eq. (24), no
hand-written mapping, any output the problem defines.

Design-dependent measures (``Formulation.uses_design``: stresses). The measure is
``c(q, t, d)``, one or several values per instant (every value against the limit). The
static problem evaluates it on its own response with its own design::

    c_static,n(x) = c(q_r(t_n) + z_n(x), t_n, x)

i.e. the static problem's stress recovery (:mod:`casmbs.design.stress`: section forces
from each element's corotational deformations of ``q_r + z_n``, ``A, I, c`` of the
section at ``x``). At ``x = d_it`` the reproduction gives ``q_r + z_n = q_dyn(t_n)``, so
``c_static,n(d_it)`` equals the dynamic stress of the simulation to round-off
(:func:`reproduction_error`, ``measure_m``; a ratio for a stress, unit 1). A measure that
is not finite at the start design (a section that gives no stress: a user section
without ``E``) is refused by :func:`check_design_measure` before any dynamic simulation.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...design.formulation import resolve
from ...dynamics.rigid3d import RigidMotion3D
from ...errors import InputError
from ...fem.assembly import System
from ...design.problem import DesignProblem

STIFFNESS_STATES = ("reference", "dynamic")
MEASURE_CHECK_RTOL = 1e-9   # the measure must equal the Euclidean norm of its components to this


@dataclass
class SystemESLModel:
    """The system-level ESL machinery of one problem and formulation.

    * ``stiffness(q, d) -> K`` (n_dof, n_dof), the internal force Jacobian (sparse SX);
    * ``constraint(q, t, d) -> c`` the squared measure (m^2) as the sum of the squared
      components (smooth at zero) when the formulation names them (``squared``), else the
      measure ``c(q, t, d)`` itself, ``n_values`` per instant (``d`` unused unless ``uses_design``);
    * ``rigid_q`` (n_grid, n_dof) the rigid configuration on the simulation grid ``t``.
    """

    system: System
    formulation: str
    limit: float
    squared: bool
    stiffness: ca.Function
    constraint: ca.Function
    measure: ca.Function
    t: np.ndarray
    rigid_q: np.ndarray
    uses_design: bool = False
    n_values: int = 1

    @property
    def n_dof(self) -> int:
        return self.system.n_dof

    @property
    def n_con(self) -> int:
        return self.system.n_con


def stiffness_function(system: System) -> ca.Function:
    """``stiffness(q, d) -> K = d g_int/dq`` (N/m, N, N m/rad), AD of ``System.internal_force``."""
    q, d = ca.SX.sym("q", system.n_dof), ca.SX.sym("d", system.n_design)
    K = ca.jacobian(system.internal_force(q, d), q)
    return ca.Function("esl_system_stiffness", [q, d], [K], ["q", "d"], ["K"])


def constraint_function(problem: DesignProblem, formulation: str) -> tuple:
    """(``c(q, t, d)``, squared): the formulation's constraint on a configuration, see :class:`SystemESLModel`."""
    form = resolve(problem, formulation)
    q, t = ca.SX.sym("q", problem.model.n_dof), ca.SX.sym("t")
    d = ca.SX.sym("d", len(problem.model.design_names))
    if form.components and not form.uses_design:
        for c in form.components:
            if c not in problem.outputs:
                raise InputError(f"formulation {str(formulation)!r}: component {c!r} is not an output of problem "
                                 f"{problem.name!r} (outputs {sorted(problem.outputs)})")
        y = problem.output_function(form.components)(q, t)
        return ca.Function("esl_constraint_sq", [q, t, d], [ca.sumsqr(y)], ["q", "t", "d"], ["c"]), True
    c = problem.measure_function(formulation)(q, t, d)
    return ca.Function("esl_constraint", [q, t, d], [c], ["q", "t", "d"], ["c"]), False


def check_design_measure(problem: DesignProblem, system: System, formulation: str, design) -> None:
    """InputError, before any dynamic simulation, when a design-dependent measure is not finite at
    ``design`` (m) in the model's reference configuration, naming the beams whose section gives no
    stress (A, I or c not finite: a user section without ``E``)."""
    form = resolve(problem, formulation)
    if not form.uses_design:
        return
    d = np.asarray(design, dtype=float)
    q0 = np.asarray(problem.model.reference_coordinates(), dtype=float)
    t0 = float(form.instants[0])
    c = np.asarray(ca.DM(problem.measure_function(formulation)(q0, t0, d)).full()).ravel()
    if np.all(np.isfinite(c)):
        return
    bad = []
    if system.element_stress is not None:
        aic = np.asarray(ca.DM(system.element_stress(d)).full())
        for j, beam in enumerate(problem.model.beams):
            missing = [k for k, v in zip(("A", "I", "c"), aic[:, j]) if not np.isfinite(v)]
            if missing:
                bad.append(f"beam {beam.name!r} ({getattr(beam.section, 'name', type(beam.section).__name__)}: "
                           f"{', '.join(missing)} not available)")
    where = ("; ".join(bad) + " (a user section needs E for the stress recovery)") if bad else \
        f"{int(np.sum(~np.isfinite(c)))} of {c.size} values not finite"
    raise InputError(f"formulation {str(formulation)!r}: the system ESL's static stress recovery gives no stress at "
                     f"the start design: {where}")


def build(problem: DesignProblem, system: System, formulation: str, t_grid) -> SystemESLModel:
    """The :class:`SystemESLModel`; solves the rigid reference on ``t_grid`` (s), the simulation grid."""
    form = resolve(problem, formulation)
    rig = problem.rigid_motion(np.asarray(t_grid, dtype=float))
    qr = rigid_configurations(rig)
    cons, squared = constraint_function(problem, formulation)
    return SystemESLModel(system=system, formulation=form.name, limit=form.limit, squared=squared,
                          stiffness=stiffness_function(system), constraint=cons,
                          measure=problem.measure_function(formulation), t=rig.t, rigid_q=qr,
                          uses_design=bool(form.uses_design), n_values=int(cons.size1_out(0)))


def rigid_configurations(rig) -> np.ndarray:
    """(n_grid, n_dof) nodal coordinates of the rigid motion at every instant of its grid (beams undeformed);
    a spatial one (:class:`casmbs.dynamics.rigid3d.RigidMotion3D`) carries them already (positions and Euler
    parameters). Nodes without a rotation (the plane-stress elements' two translations) take their position."""
    if isinstance(rig, RigidMotion3D):
        return np.array(rig.q)
    model = rig.model
    q = np.zeros((len(rig.t), model.n_dof))
    for n in model.nodes:
        i = model.node_dofs(n)
        q[:, i[:2]] = rig.position(n)
        if len(i) > 2:
            q[:, i[2]] = rig.rotation(n)
    return q


@dataclass
class SystemLoadCases:
    """The system ESL load cases of one simulated design, one column per constraint instant.

    ``q_ref`` (n_dof, N) rigid configurations, ``q_lin`` (n_dof, N) stiffness states,
    ``u`` (n_dof, N) deformations (m, rad), ``g`` (n_dof, N) ESLs (N, N m), ``e``
    (n_con, N) joint linearization remainders (m, rad), ``scale`` (n_dof, N) the
    diagonals of K_t at the cycle's design, ``t`` (N,) s, ``design`` (m).
    """

    t: np.ndarray
    q_ref: np.ndarray
    q_lin: np.ndarray
    u: np.ndarray
    g: np.ndarray
    e: np.ndarray
    scale: np.ndarray
    design: np.ndarray
    stiffness: str


def _instant_grid_index(model: SystemESLModel, t) -> np.ndarray:
    k = np.searchsorted(model.t, np.asarray(t) - 1e-9)
    k = np.clip(k, 0, len(model.t) - 1)
    if np.any(np.abs(model.t[k] - t) > 1e-9):
        raise InputError(f"system ESL: instants {np.asarray(t)[np.abs(model.t[k] - t) > 1e-9][:3]} s are not on the "
                         f"rigid reference's grid")
    return k


def load_cases(model: SystemESLModel, traj, instant_idx, stiffness: str = "reference") -> SystemLoadCases:
    """The ESLs ``g_eq(t_n) = K_t u_n`` of a trajectory at the given instant indices."""
    if stiffness not in STIFFNESS_STATES:
        raise InputError(f"stiffness: must be one of {STIFFNESS_STATES} for eqsl_frame=system, got {stiffness!r}")
    idx = np.asarray(instant_idx, dtype=int)
    t = np.asarray(traj.t)[idx]
    q_ref = model.rigid_q[_instant_grid_index(model, t)].T
    q_dyn = np.asarray(traj.q)[idx].T
    u = q_dyn - q_ref
    q_lin = q_ref if stiffness == "reference" else q_dyn
    d = np.asarray(traj.design, dtype=float)
    N = len(idx)
    g = np.zeros_like(u)
    scale = np.zeros_like(u)
    e = np.zeros((model.n_con, N))
    for n in range(N):      # K sparse: dense it was (n_dof)^2 per instant (72 MB at 3006 dofs)
        K = _sparse(model.stiffness(q_lin[:, n], d))
        C = np.asarray(ca.DM(model.system.phi_q(q_ref[:, n], t[n])).full())
        g[:, n] = K @ u[:, n]
        e[:, n] = C @ u[:, n]
        scale[:, n] = np.abs(K.diagonal())
    return SystemLoadCases(t=t, q_ref=q_ref, q_lin=q_lin, u=u, g=g, e=e, scale=scale, design=d, stiffness=stiffness)


def static_response(model: SystemESLModel, cases: SystemLoadCases, design) -> tuple:
    """(z (n_dof, N), lam (n_con, N)): the linear static response of every load case at ``design`` (m)."""
    d = np.asarray(design, dtype=float)
    n, m = model.n_dof, model.n_con
    Z, L = np.zeros((n, len(cases.t))), np.zeros((m, len(cases.t)))
    import scipy.sparse as sps                  # lazy: scipy's import is a third of the CLI's start-up
    from scipy.sparse.linalg import splu
    for k, tk in enumerate(cases.t):            # sparse LU: a dense solve was (n_dof + n_con)^3 per instant
        K = _sparse(model.stiffness(cases.q_lin[:, k], d))
        C = _sparse(model.system.phi_q(cases.q_ref[:, k], tk))
        A = sps.bmat([[K, C.T], [C, None]], format="csc")
        b = np.concatenate([cases.g[:, k], cases.e[:, k]])
        lu = splu(A)
        sol = lu.solve(b)
        sol += lu.solve(b - A @ sol)        # one refinement: the saddle's rows span 1e8 (K) to 1 (C)
        Z[:, k], L[:, k] = sol[:n], sol[n:]
    return Z, L


def _sparse(dm):
    """A CasADi matrix as a scipy CSC matrix (structural nonzeros kept)."""
    import scipy.sparse as sps
    dm = ca.DM(dm)
    colind, row = dm.sparsity().get_ccs()
    return sps.csc_matrix((np.asarray(dm.nonzeros(), dtype=float), np.asarray(row), np.asarray(colind)),
                          shape=dm.shape)


def measure_values(model: SystemESLModel, q: np.ndarray, t: np.ndarray, design=None) -> np.ndarray:
    """(n_values, N) every value of the formulation's measure at configurations ``q`` (n_dof, N),
    instants ``t`` (N,) and ``design`` (m; needed when the measure ``uses_design``, unused otherwise)."""
    n = q.shape[1]
    nd = model.measure.size1_in(2)
    if design is None:
        if model.uses_design:
            raise InputError(f"formulation {model.formulation!r}: its measure depends on the design; pass the design")
        design = np.zeros(nd)
    d = np.repeat(np.asarray(design, dtype=float).reshape(nd, 1), n, axis=1)
    return np.asarray(model.measure.map(n)(q, np.asarray(t)[None, :], d)).reshape(-1, n)


def measures(model: SystemESLModel, q: np.ndarray, t: np.ndarray, design=None) -> np.ndarray:
    """(N,) the formulation's measure (m) at each instant, of several values their maximum
    (as :func:`casmbs.design.responses.measure_history`); arguments as :func:`measure_values`."""
    return measure_values(model, q, t, design).max(axis=0)


def reproduction_error(model: SystemESLModel, cases: SystemLoadCases) -> dict:
    """How exactly the static response at the cycle's design reproduces the simulation.

    ``u_rel``: max_n ||z_n - u_n|| / ||u_n||; ``measure_m``: max over the instants and values of
    |c(q_r + z_n, t_n, d_it) - c(q_dyn(t_n), t_n, d_it)| (m; a ratio, unit 1, for a stress): for a
    design-dependent measure the static problem's own stress recovery against the dynamic stress;
    ``e_max``: max |e_n| (m, rad), the joints' linearization remainder.
    """
    Z, _ = static_response(model, cases, cases.design)
    nu = np.linalg.norm(cases.u, axis=0)
    rel = np.linalg.norm(Z - cases.u, axis=0) / np.where(nu > 0, nu, 1.0)
    c_static = measure_values(model, cases.q_ref + Z, cases.t, cases.design)
    c_dyn = measure_values(model, cases.q_ref + cases.u, cases.t, cases.design)
    return {"u_rel": float(rel.max()), "measure_m": float(np.abs(c_static - c_dyn).max()),
            "e_max": float(np.abs(cases.e).max()) if cases.e.size else 0.0}


def check_measure(model: SystemESLModel, cases: SystemLoadCases) -> None:
    """InputError when the squared constraint is not the square of the formulation's measure."""
    if not model.squared:
        return
    q = cases.q_ref + cases.u
    n = q.shape[1]
    d = np.zeros((model.constraint.size1_in(2), n))
    c = np.asarray(model.constraint.map(n)(q, cases.t[None, :], d)).ravel()
    m = measures(model, q, cases.t)
    err = np.abs(np.sqrt(np.maximum(c, 0)) - m)
    if err.max() > MEASURE_CHECK_RTOL * max(m.max(), 1e-12):
        raise InputError(f"formulation {model.formulation!r}: its measure is not the Euclidean norm of its "
                         f"components (differs by {err.max():.3e} m); the system ESL constraint needs that, or "
                         f"no components")
