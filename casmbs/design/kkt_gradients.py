"""The constraint values and their gradients for the KKT check (:func:`casmbs.design.optimality.kkt_check`),
by the design's size: CasADi AD through every rootfinder (at most :data:`AD_MAX_DESIGN` variables), the
forward sensitivities or the discrete adjoint along the simulation (above :data:`DENSE_MAX_DESIGN` with fewer
values than variables; checkpointed when the stored trajectory's seeds would pass
:data:`KKT_STORED_SEEDS_MAX_MB`), the candidate active rows only when there are more values than variables
(a dense Jacobian of every value would be n_values x n_design), and through the reduction when FFR bases
follow the design. An aggregated run (KS, p-norm: :mod:`casmbs.design.aggregation`) is checked on its
aggregates (:func:`aggregate_gradients`), the constraints its optimizer had."""
from __future__ import annotations

import casadi as ca
import numpy as np

from .formulation import resolve

# above this many design variables the gradients come from the forward sensitivities: CasADi AD through
# every rootfinder took 17 s to build and evaluate for the robot's 40 variables, the forward 0.5 s
AD_MAX_DESIGN = 8
# above this many design variables the bound multipliers are eliminated (no matrix of the design's size squared)
DENSE_MAX_DESIGN = 200
# the discrete adjoint's seeds on the stored trajectory (layout size x padded values x steps, dense) above
# this many MB: the checkpointed adjoint instead, at KKT_CHECKPOINT_MB (the robot at 500 design elements per
# link, Eq. 22's 67 values: 9 GB of seeds, twice)
KKT_STORED_SEEDS_MAX_MB = 500.0
KKT_CHECKPOINT_MB = 300.0


def ad_values_and_gradients(problem, formulation: str, sim, d) -> tuple:
    """(|c|, d|c|/dd) at the instants by CasADi AD of the squared measure through the simulation."""
    from .responses import constraint_function

    dm = ca.MX.sym("d", d.size)
    c2 = constraint_function(problem, formulation, sim, squared=True)(dm)
    C2, J2 = (np.asarray(a) for a in ca.Function("constraint_jacobian", [dm], [c2, ca.jacobian(c2, dm)])(d))
    C = np.sqrt(np.maximum(C2.ravel(), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return C, J2 / (2 * C[:, None])


#: candidate active values whose gradients the large check takes (the seeds of one compiled adjoint sweep)
MAX_CANDIDATE_ROWS = 8


def rows_only_check(problem, formulation, d) -> bool:
    """Whether the check takes the gradients of the candidate active values only: more constraint values
    than design variables (a dense Jacobian of every value would be n_values x n_design: 134,067 x 2,000,
    2.1 GB, for the robot's stresses at 500 design elements per link)."""
    form = resolve(problem, formulation)
    return len(form.instants) * problem.measure_size(formulation) > d.size


def candidate_rows(problem, formulation, d, limit: float, active_rtol: float) -> tuple:
    """(|c| at the candidate rows, their gradients (k, n_design), the rows (indices into every value)): the
    values within ``active_rtol`` of the limit or of their own maximum (the windows of
    :func:`stationarity_report`), at most :data:`MAX_CANDIDATE_ROWS` of them (the largest), by the discrete
    adjoint along a checkpointed trajectory (:mod:`casmbs.design.checkpointed_adjoint`: memory bounded).
    The values come from that adjoint's own forward run (no stored trajectory); on a simulator that already
    has a checkpointed adjoint (the optimizer's) it takes its schedule and seed count, so it reuses its
    compiled sweeps (one backward pass per block of that many rows) instead of compiling new ones. Every
    value's multiplier outside these rows is zero by construction, so the active sets of the report are
    those of the full check (up to the cap)."""
    import casadi as ca
    from .adjoint_sweep import padded_seeds
    from .checkpointed_adjoint import CheckpointedAdjoint, configuration_on, stepwise_functional
    from .checkpointing import CheckpointOptions
    from .sensitivities import evaluator

    ev = evaluator(problem, formulation)
    fn = stepwise_functional(ev)                       # every value (instant-major), from one checkpointed run
    options, width = configuration_on(ev.sim) or (CheckpointOptions("binomial"), padded_seeds(MAX_CANDIDATE_ROWS))
    adj = CheckpointedAdjoint(ev.sim, fn, options, width=width)
    fwd = adj.forward(d)
    a = np.abs(fwd.f)
    window = (a >= limit * (1 - active_rtol)) | (a >= a.max() * (1 - active_rtol))
    rows = np.flatnonzero(window)
    rows = np.sort(rows[np.argsort(-a[rows], kind="stable")][:MAX_CANDIDATE_ROWS])
    Cs, ds = ca.MX.sym("C", fn.measure.size1_out(0), len(fn.times)), ca.MX.sym("d", d.size)
    pick = ca.Function("kkt_candidate_rows", [Cs, ds], [ca.vec(Cs)[rows.tolist()]])   # instant-major rows
    c, J = adj.gradient(fwd, outer=pick)
    c = np.asarray(c).ravel()
    return np.abs(c), np.asarray(J) * np.sign(c)[:, None], rows


def stored_seed_mb(ev) -> float:
    """MB of the stored-trajectory discrete adjoint's seeds for ``ev`` (a ConstraintSensitivities): the
    reverse mode's adjoint of the packed trajectory, layout size x padded values x (N + 1) doubles."""
    from .adjoint_sweep import padded_seeds
    return ev.sim.layout.size * padded_seeds(ev.n_instants) * len(ev.sim.t) * 8 / 1e6


def _checkpointed(ev):
    """The constraint along a checkpointed trajectory: the schedule of the last adjoint built on the same
    simulator (the optimizer's: its compiled sweeps are reused) or, without one, uniform within
    ``KKT_CHECKPOINT_MB`` (a new schedule's sweeps are new C: at 500 elements per link the check built and
    compiled 12 MB and peaked at 3.05 GB against the optimizer's 1.8 GB)."""
    from .checkpointed_adjoint import CheckpointedConstraint, configuration_on
    from .checkpointing import CheckpointOptions
    options = (configuration_on(ev.sim) or (CheckpointOptions("uniform", memory_mb=KKT_CHECKPOINT_MB),))[0]
    return CheckpointedConstraint(ev, options)


def constraint_gradients(problem, formulation, d, sim, form, rows_only: bool, ffr_basis: str,
                         active_rtol: float) -> tuple:
    """(|c|, d|c|/dd, rows, how) for the KKT check at ``d``: ``rows`` the candidate rows of
    :func:`candidate_rows` (``rows_only``) or None (every value); the route by the design's size (the
    module docstring), ``how`` its one-line description for the report."""
    rows = None
    if ffr_basis == "follow" and problem.model.ffr_bodies:
        from .basis_following import FollowingBasis
        C, J = FollowingBasis(problem, formulation).values_and_jacobian(d, "forward")
        C, J = np.abs(C), J * np.sign(C)[:, None]
        gradients = "exact, through the reduction (the bases following the design; forward sensitivities)"
    elif rows_only:
        C, J, rows = candidate_rows(problem, formulation, d, form.limit, active_rtol)
        gradients = (f"exact (discrete adjoint along a checkpointed trajectory) of the {len(rows)} candidate active "
                     f"values only (casmbs.design.optimality.candidate_rows)")
    elif d.size > AD_MAX_DESIGN:
        from .sensitivities import evaluator
        ev = evaluator(problem, formulation)
        adjoint = d.size > DENSE_MAX_DESIGN and ev.n_instants < d.size
        way = "discrete adjoint" if adjoint else "forward sensitivities"
        if adjoint and stored_seed_mb(ev) > KKT_STORED_SEEDS_MAX_MB:
            ev = _checkpointed(ev)
            way = f"checkpointed discrete adjoint ({ev.adjoint.options.schedule})"
        c, Jc = ev.values_and_jacobian(d, "discrete_adjoint" if adjoint else "forward")
        C, J = np.abs(c), Jc * np.sign(c)[:, None]          # |c| and its gradient, as sqrt(c^2) by AD
        gradients = f"exact ({way} along the simulation, casmbs.design.sensitivities)"
    else:
        C, J = ad_values_and_gradients(problem, formulation, sim, d)
        gradients = "exact (CasADi AD through the simulation, static start and every Newton step)"
    return C, J, rows, gradients


def aggregate_gradients(problem, formulation, d, aggregation) -> tuple:
    """(values ``limit A`` (n_agg,), their gradients (n_agg, n_design), names, how) of the aggregated
    constraint ``limit A(c / limit) <= limit`` that an aggregated nested run constrained
    (:class:`casmbs.design.aggregation.AggregatedConstraint`, the same evaluator as the optimizer's).

    The gradients: the discrete adjoint (one backward sweep for every aggregate) when there are fewer
    aggregates than design variables, along a checkpointed trajectory when the stored one's seeds would pass
    :data:`KKT_STORED_SEEDS_MAX_MB` (with the optimizer's schedule where its simulator has one: its compiled
    sweeps are reused, :func:`casmbs.design.checkpointed_adjoint.configuration_on`); else the forward
    sensitivities (one direction per variable: the check of 200 variables by them took minutes)."""
    from .sensitivities import evaluator

    ev = evaluator(problem, formulation, aggregation)
    names = aggregate_names(ev.constraint)
    if ev.n_instants >= d.size:
        c, J = ev.values_and_jacobian(d, "forward")
        return c, J, names, "exact (forward sensitivities of the aggregates along the simulation)"
    way = "discrete adjoint of the aggregates"
    if stored_seed_mb(ev) > KKT_STORED_SEEDS_MAX_MB:
        from .checkpointed_adjoint import CheckpointedConstraint, configuration_on
        from .checkpointing import CheckpointOptions
        options = (configuration_on(ev.sim) or (CheckpointOptions("uniform", memory_mb=KKT_CHECKPOINT_MB),))[0]
        ev = CheckpointedConstraint(ev, options)
        way += f" along a checkpointed trajectory ({options.schedule})"
    c, J = ev.values_and_jacobian(d, "discrete_adjoint")
    return c, J, names, f"exact ({way}, casmbs.design.sensitivities)"


def aggregate_names(constraint) -> list:
    """One name per value of an :class:`~casmbs.design.aggregation.AggregatedConstraint`: its member groups'
    names, ``all``, ``component i`` or ``t = ... s``."""
    group = constraint.aggregation.group
    if group == "member":
        return [name for name, _ in constraint.groups]
    if group == "global":
        return ["all"]
    if group == "component":
        return [f"component {i}" for i in range(constraint.size)]
    return [f"t = {t:.6g} s" for t in constraint.instants]
