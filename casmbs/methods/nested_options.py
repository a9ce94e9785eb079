"""The nested method's options: declared once, parsed, and the driver and gradient choices.

What :func:`casmbs.methods.nested.solve` reads before it builds anything (the options' meanings are in
:mod:`casmbs.methods.nested`'s docstring and in their declarations below): the method's own
:data:`OPTIONS`, the filter SQP's (:data:`casmbs.methods.sqp_options.SQP_DECLARED`) and MMA's checked by the
driver that knows them, the aggregation and checkpointing records, ``driver=auto`` and ``gradients=auto``
resolved. Kept apart from the evaluation (:mod:`casmbs.methods.nested_model`) and the drivers
(:mod:`casmbs.methods.nested_drivers`): input checks that run in milliseconds and fail before any
simulation, the polish of the EQSL certificate and the solve job use them alone. Re-exported by
:mod:`casmbs.methods.nested`.
"""
from __future__ import annotations

from ..errors import InputError
from ..optim.mma import MMA_OPTIONS, check_options as check_mma_options
from . import nested_ffr
from .options import MethodOptions, Option, OptionSet, parse_number
from .sqp_options import SQP_DECLARED
from ..design.aggregation import GROUPS as AGGREGATE_GROUPS
from ..design.aggregation import METHODS as AGGREGATES
from ..design.checkpointing import SCHEDULES, CheckpointOptions
from ..design.sensitivities import MODES

DRIVERS = ("auto", "sqp", "mma", "ipopt", "ipopt-lbfgs", "sqpmethod")
#: driver=auto: the filter SQP (a dense n x n BFGS matrix, dense QPs) up to this many design variables, MMA above
AUTO_SQP_MAX_DESIGN = 100
DEFAULTS = {"driver": "auto", "sensitivity": None, "gradients": "auto", "fd_step": 1e-6, "max_iter": 100,
            "kkt_check": True, "aggregate": "none", "ks_rho": None, "pnorm_p": None, "aggregate_over": "global",
            "every_step": False, "checkpoint": "off", "adjoint_memory_mb": None, "checkpoints": None,
            "ffr_basis": nested_ffr.DEFAULT}
GRADIENTS = ("forward", "adjoint", "auto")
IPOPT_DEFAULTS = {"hessian_approximation": "limited-memory", "print_level": 0, "sb": "yes", "tol": 1e-8}
SQPMETHOD_DEFAULTS = {"hessian_approximation": "limited-memory", "qpsol": "qrqp", "print_header": False,
                      "print_iteration": False, "print_status": False, "tol_pr": 1e-6, "tol_du": 1e-6}


#: the method's own options, declared once (their defaults: :data:`DEFAULTS`)
OPTIONS = OptionSet("nested", (
    Option("driver", "choice", DEFAULTS["driver"], "the optimizer: auto (the filter SQP up to 100 design variables, "
           "MMA above), sqp (casmbs/optim/filter_sqp.py), mma (casmbs/optim/mma.py), Ipopt (L-BFGS) or CasADi's sqpmethod", choices=DRIVERS),
    Option("gradients", "choice", DEFAULTS["gradients"], "exact gradients: auto takes the discrete adjoint when "
           "there are fewer constraint values than design variables", choices=GRADIENTS),
    Option("sensitivity", "choice", DEFAULTS["sensitivity"], "forces a mode of casmbs/design/sensitivities.py "
           "(adjoint: CasADi's reverse mode; not with gradients)", choices=MODES),
    Option("fd_step", "float", DEFAULTS["fd_step"], "relative forward-difference step (nested-fd only)",
           minimum=0, exclusive=True, below=0.1),
    Option("max_iter", "int", DEFAULTS["max_iter"], "iterations at most", minimum=1),
    Option("kkt_check", "bool", DEFAULTS["kkt_check"], "the driver's multipliers checked against exact "
           "Jacobians at the result"),
    Option("aggregate", "choice", DEFAULTS["aggregate"], "the constraint values aggregated (KS or p-norm)",
           choices=AGGREGATES),
    Option("ks_rho", "float", DEFAULTS["ks_rho"], "KS parameter (unset: 100)"),
    Option("pnorm_p", "float", DEFAULTS["pnorm_p"], "p-norm exponent (unset: 20)"),
    Option("aggregate_over", "choice", DEFAULTS["aggregate_over"], "one aggregate in all, per component or per "
           "instant", choices=AGGREGATE_GROUPS),
    Option("every_step", "bool", DEFAULTS["every_step"], "the limit at every time step instead of the "
           "formulation's instants"),
    Option("checkpoint", "choice", DEFAULTS["checkpoint"], "the discrete adjoint's forward trajectory stored "
           "whole (off) or at checkpoints, recomputed between them (uniform, or binomial: Griewank's revolve)",
           choices=SCHEDULES),
    Option("adjoint_memory_mb", "number", DEFAULTS["adjoint_memory_mb"], "memory budget of the stored trajectory "
           "(MB), which sets the number of snapshots (with checkpoint=uniform|binomial)", unit="MB"),
    Option("checkpoints", "number", DEFAULTS["checkpoints"], "number of snapshots (instead of a budget)"),
    nested_ffr.OPTION,
))
DECLARED = MethodOptions("nested", "simulate, exact forward (or adjoint) sensitivities through every converged Newton "
                         "step, a filter line-search SQP", (OPTIONS, SQP_DECLARED),
                         passthrough="with driver=mma an MMA option (mma_variant=mma|gcmma, approximations=filtered|design "
                                     "(with a design filter: MMA's approximations in the filtered design, default), "
                                     "move, tol_kkt, ...); with driver=ipopt, "
                                     "ipopt-lbfgs or sqpmethod any other name is that driver's option")
DECLARED_FD = MethodOptions("nested-fd", "the paper's baseline: the same SQP with forward-difference gradients, "
                            "one extra simulation per design variable", (OPTIONS, SQP_DECLARED),
                            passthrough=DECLARED.passthrough)


def parse_options(options: dict, fd: bool, n_design: int | None = None) -> tuple:
    """(own options, driver options) from ``--solver-option`` strings: the method's own by :data:`OPTIONS`,
    the filter SQP's by :data:`SQP_DECLARED` (driver=sqp), MMA's by :data:`casmbs.optim.mma.MMA_OPTIONS`;
    other drivers' options pass through, numbers parsed. With ``n_design``, ``driver=auto`` is resolved
    (``own["driver_choice"]`` the reason); without it its options are checked against both drivers it may pick."""
    options = dict(options or {})
    own = OPTIONS.parse({k: v for k, v in options.items() if OPTIONS.find(k) is not None})
    passthrough = {k: parse_number(v) for k, v in options.items() if OPTIONS.find(k) is None}
    for name in ("sensitivity", "gradients"):
        if fd and name in options:
            raise InputError(f"solver option {name!r}: nested-fd uses forward differences; use --method nested")
    if "sensitivity" in options and "gradients" in options:
        raise InputError("solver options 'sensitivity' and 'gradients': give one of them, not both")
    own["aggregation"] = _aggregation(own, options)
    own["checkpointing"] = _checkpointing(own, options, fd)
    if not fd and "fd_step" in options:
        raise InputError("solver option 'fd_step': only for --method nested-fd")
    if n_design is not None:
        own["driver"], own["driver_choice"] = choose_driver(own["driver"], n_design)
    passthrough = _check_driver_options(own["driver"], passthrough)
    return own, passthrough


def choose_driver(driver: str, n_design: int) -> tuple:
    """(driver, reason): ``auto`` is the filter SQP up to :data:`AUTO_SQP_MAX_DESIGN` design variables, else MMA."""
    if driver != "auto":
        return driver, f"forced (driver={driver})"
    pick = "sqp" if n_design <= AUTO_SQP_MAX_DESIGN else "mma"
    return pick, f"auto: {n_design} design variable(s), {'at most' if pick == 'sqp' else 'more than'} " \
                 f"{AUTO_SQP_MAX_DESIGN}"


def _check_driver_options(driver: str, passthrough: dict) -> dict:
    """The driver options checked (``auto``: each name by the driver that knows it): the filter SQP's by
    :data:`SQP_DECLARED`, MMA's by :func:`casmbs.optim.mma.check_options`; the others pass through."""
    if driver == "ipopt-lbfgs" and passthrough.get("hessian_approximation", "limited-memory") != "limited-memory":
        raise InputError(f"solver option 'hessian_approximation': driver 'ipopt-lbfgs' is limited-memory, got "
                         f"{passthrough['hessian_approximation']!r} (use driver=ipopt)")
    if driver not in ("sqp", "mma", "auto"):
        return passthrough
    mma_names = {k: v for k, v in passthrough.items() if k in MMA_OPTIONS and (driver != "sqp")}
    rest = {k: v for k, v in passthrough.items() if k not in mma_names}
    if driver == "mma" and rest:
        name = sorted(rest)[0]
        raise InputError(f"solver option {name!r}: unknown for driver 'mma' "
                         f"(known: {', '.join(sorted(list(MMA_OPTIONS) + list(DEFAULTS)))})")
    unknown = sorted(k for k in rest if SQP_DECLARED.find(k) is None)
    if driver == "auto" and unknown:
        known = sorted({o.name for o in SQP_DECLARED.options} | set(MMA_OPTIONS))
        raise InputError(f"solver option {unknown[0]!r}: unknown for driver 'auto' (the filter SQP's and MMA's: "
                         f"{', '.join(known)}); the method's own: casmbs options nested")
    try:
        check_mma_options(mma_names)
    except ValueError as exc:
        raise InputError(f"solver {exc} (driver {driver!r})") from None
    return {**SQP_DECLARED.parse(rest, defaults=False), **mma_names} if rest else dict(mma_names)


def _aggregation(own: dict, options: dict):
    """The :class:`~casmbs.design.aggregation.Aggregation` of the options, or None (the instants as now)."""
    from ..design.aggregation import GROUPS, METHODS, Aggregation
    method = own["aggregate"]
    if method not in METHODS:
        raise InputError(f"solver option 'aggregate': must be one of {METHODS}, got {method!r}")
    for name, needs in (("ks_rho", "ks"), ("pnorm_p", "pnorm")):
        if name in options and method != needs:
            raise InputError(f"solver option {name!r}: only with aggregate={needs}, got aggregate={method!r}")
    if "aggregate_over" in options and method == "none":
        raise InputError("solver option 'aggregate_over': only with aggregate=ks or aggregate=pnorm")
    if own["aggregate_over"] not in GROUPS:
        raise InputError(f"solver option 'aggregate_over': must be one of {GROUPS}, got {own['aggregate_over']!r}")
    if method == "none" and not own["every_step"]:
        return None
    par = own["ks_rho"] if method == "ks" else own["pnorm_p"] if method == "pnorm" else None
    par = float(par) if isinstance(par, int) and not isinstance(par, bool) else par
    return Aggregation(method, par, own["every_step"], own["aggregate_over"]).validate()


def _checkpointing(own: dict, options: dict, fd: bool) -> CheckpointOptions:
    """The :class:`~casmbs.design.checkpointing.CheckpointOptions` of the options (checked)."""
    ck = CheckpointOptions(own["checkpoint"], own["adjoint_memory_mb"], own["checkpoints"]).validate()
    if ck.enabled and fd:
        raise InputError("solver option 'checkpoint': the discrete adjoint's; use --method nested")
    other = ("gradients=forward" if own["gradients"] == "forward" else
             f"sensitivity={own['sensitivity']}" if own["sensitivity"] not in (None, "discrete_adjoint") else None)
    if ck.enabled and other:
        raise InputError(f"solver option 'checkpoint': needs the discrete adjoint (gradients=adjoint or auto), "
                         f"got {other}")
    return ck


def choose_gradients(gradients: str, n_values: int, n_design: int) -> tuple:
    """(sensitivity mode, reason) for ``gradients`` forward|adjoint|auto: auto takes the discrete adjoint
    when there are fewer constraint values than design variables (one backward sweep per value against
    one forward direction per variable), else forward."""
    if gradients == "forward":
        return "forward", "forced (gradients=forward)"
    if gradients == "adjoint":
        return "discrete_adjoint", "forced (gradients=adjoint)"
    mode = "discrete_adjoint" if n_values < n_design else "forward"
    return mode, f"auto: {n_values} constraint value(s), {n_design} design variable(s)"
