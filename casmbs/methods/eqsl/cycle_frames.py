"""The two frames of the EQSL cycle's steps 3 and 5: :class:`BodyCycle` (the paper's body frames and their
Eq. (24) mapping, :mod:`casmbs.methods.eqsl.per_body`) and :class:`SystemCycle` (system-level ESLs on the whole
mechanism, :mod:`casmbs.methods.eqsl.system_level`), and :func:`select_frame`, which picks one for ``auto``."""
from __future__ import annotations

import numpy as np

from ...design.formulation import name_of, resolve
from ...errors import InputError
from . import per_body as esl
from . import system_level as esl_system
from . import system_static as eqsl_system
from .static_problems import StaticProblem

MM = 1e-3  # m per NLP unit of the design and of the static responses (mm, mrad)
MAPPING_EXACT_TOL = 1e-12   # m: Eq. (24) counts as exact below this (rounding is ~1e-16 m)


def hinge_note(problem, max_error_m: float, tol_m: float) -> str:
    if max_error_m <= tol_m:
        return (f"Eq. (24) reproduces the true deflections to {max_error_m:.1e} m at every simulated design "
                f"(tolerance {tol_m:.0e} m)")
    why = f" ({problem.eqsl_mapping_note})" if problem.eqsl_mapping_note else ""
    return (f"Eq. (24) differs from the true deflections by up to {max_error_m * 1e3:.4g} mm{why}; the static "
            f"problem then constrains a different measure than the dynamic one")


class BodyCycle:
    """Steps 3 and 5 with the paper's per-body ESLs and Eq. (24) (:mod:`casmbs.methods.eqsl.per_body`)."""

    name = "body"

    def __init__(self, problem, formulation, model, n_cases, opts, driver: str = "ipopt"):
        self.problem, self.formulation, self.model, self.opts = problem, formulation, model, opts
        self.static = StaticProblem(model, n_cases, problem.lower, problem.upper, opts["max_iter"], opts["tol"],
                                    driver)
        self.map_err_max = 0.0

    def describe(self) -> str:
        return f"{len(self.model.bodies)} bodies, {self.model.n_local} local dofs"

    def cases(self, traj, idx):
        return esl.load_cases(self.model, traj, idx, self.opts["stiffness"])

    def record(self, traj, idx, cases) -> dict:
        err = esl.mapping_error(self.problem, self.model, traj, idx)
        mapped = np.sqrt(np.sum(esl.mapped_components(self.model, cases.a0, cases.u) ** 2, axis=0))
        self.map_err_max = max(self.map_err_max, float(err.max()))
        return {"mapped_max_constraint_mm": float(mapped.max() / MM),
                "mapping_error_mm": {c: float(e / MM) for c, e in zip(self.model.components, err)}}

    def extra(self) -> dict:
        return {"mapping_exact": self.map_err_max <= MAPPING_EXACT_TOL, "mapping_max_error_mm": 1e3 * self.map_err_max,
                "mapping_note": hinge_note(self.problem, self.map_err_max, MAPPING_EXACT_TOL)}


class SystemCycle:
    """Steps 3 and 5 with system-level ESLs (:mod:`casmbs.methods.eqsl.system_level`), no mapping."""

    name = "system"

    def __init__(self, problem, formulation, system, t_grid, n_cases, opts, driver: str = "ipopt"):
        self._esl = esl_system
        self.model = esl_system.build(problem, system, formulation, t_grid)
        agg = opts.get("aggregation")
        self.aggregation = None if agg is None else eqsl_system.CaseAggregation.of(
            problem, name_of(formulation), agg, self.model.n_values)
        self.static = eqsl_system.SystemStaticProblem(self.model, n_cases, problem.lower, problem.upper,
                                                      opts["max_iter"], opts["tol"], driver, self.aggregation)
        self.opts = opts
        self.repro = {"u_rel": 0.0, "measure_m": 0.0, "e_max": 0.0}
        self._checked = False

    def describe(self) -> str:
        return f"whole mechanism, {self.model.n_dof} dofs and {self.model.n_con} joint rows per load case"

    def cases(self, traj, idx):
        cases = self._esl.load_cases(self.model, traj, idx, self.opts["stiffness"])
        if not self._checked:
            self._esl.check_measure(self.model, cases)
            self._checked = True
        return cases

    def record(self, traj, idx, cases) -> dict:
        rep = self._esl.reproduction_error(self.model, cases)
        self.repro = {k: max(self.repro[k], v) for k, v in rep.items()}
        return {"reproduction_u_rel": rep["u_rel"], "reproduction_measure_mm": rep["measure_m"] / MM,
                "joint_linearization_max": rep["e_max"]}

    def extra(self) -> dict:
        return {"reproduction": {"u_rel_max": self.repro["u_rel"], "measure_max_error_mm": self.repro["measure_m"] / MM,
                                 "joint_linearization_max": self.repro["e_max"]},
                "rigid_motion_removal": "u_n = q_dyn(t_n) - q_rigid(t_n); the frozen mechanism (all joints, drives "
                                        "at t_n) has no rigid-body mode, its joint rows fix every rigid dof",
                "stiffness_reference": ("rigid configuration of each instant (undeformed, linear stiffness)"
                                        if self.opts["stiffness"] == "reference" else
                                        "simulated configuration of each instant (with geometric stiffness)")}


def select_frame(problem, formulation: str, requested: str, system, traj, idx) -> tuple:
    """(frame, reason, body ESL model or None): ``requested`` or, for ``auto``, body where Eq. (24) is exact.

    ``auto`` picks ``body`` when the problem declares an ``eqsl_mapping`` for the formulation's
    components (or, declaring none, one is derived from its bodies and joints,
    :func:`casmbs.methods.eqsl.per_body.derive_mapping`), gives no ``eqsl_mapping_note`` (the note says why
    the chain is not exact), and Eq. (24) reproduces the true outputs of the start design's
    simulation ``traj`` to ``MAPPING_EXACT_TOL``; ``system`` otherwise (``traj`` is used by ``auto`` only).
    """
    if requested == "system":
        return "system", "requested (eqsl_frame=system)", None
    if requested == "body":
        return "body", "requested (eqsl_frame=body)", esl.build(problem, system, formulation)
    form = resolve(problem, formulation)
    if form.uses_design:
        return "system", ("the formulation's measure depends on the design (a stress), which the per-body Eq. (24) "
                          "static problem does not constrain"), None
    mapping, origin = problem.eqsl_mapping, "declared"
    if not mapping:
        mapping, why = esl.derive_mapping(problem, formulation)
        if not mapping:
            return "system", f"the problem declares no eqsl_mapping (Eq. 24) and none is derived: {why}", None
        origin = "derived from the bodies and joints"
    missing = [c for c in form.components if c not in mapping]
    if not form.components or missing:
        return "system", f"eqsl_mapping does not cover the formulation's components (missing {missing})", None
    if problem.eqsl_mapping_note:
        return "system", f"the problem notes that its Eq. (24) chain is not exact: {problem.eqsl_mapping_note}", None
    try:
        model = esl.build(problem, system, formulation)
    except InputError as exc:
        return "system", f"the per-body ESL model cannot be built: {exc}", None
    err = float(esl.mapping_error(problem, model, traj, idx).max())
    if err <= MAPPING_EXACT_TOL:
        return "body", (f"the Eq. (24) chain ({origin}) reproduces the outputs of the start design to {err:.1e} m "
                        f"(<= {MAPPING_EXACT_TOL:.0e} m)"), model
    return "system", (f"the Eq. (24) chain ({origin}) is off by {err * 1e3:.4g} mm at the start design "
                      f"(> {MAPPING_EXACT_TOL:.0e} m)"), None


def check_frame_options(opts: dict) -> None:
    """The ``stiffness`` option refused where the frame asked for has no such reference state, naming both."""
    frame, stiff = opts["eqsl_frame"], opts["stiffness"]
    allowed = {"body": esl.STIFFNESS_STATES, "system": esl_system.STIFFNESS_STATES,
               "auto": tuple(s for s in esl.STIFFNESS_STATES if s in esl_system.STIFFNESS_STATES)}[frame]
    if stiff not in allowed:
        raise InputError(f"eqsl option 'stiffness': {stiff!r} is not available with eqsl_frame={frame} (there: "
                         f"{', '.join(allowed)}; body: {', '.join(esl.STIFFNESS_STATES)}; system: "
                         f"{', '.join(esl_system.STIFFNESS_STATES)})")
