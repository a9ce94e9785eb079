"""The EQSL cycle's options, declared once (:mod:`casmbs.methods.options`), and their parser: the frame, the
Eq. (19) reading and threshold, the static problem's driver and fallback, the feasible end and the polish
(the certificate). Used by :mod:`casmbs.methods.eqsl.cycle` and the method tables."""
from __future__ import annotations

import numpy as np

from . import per_body as esl
from .certificate import POLISH_PREFIX
from .static_adjoint import DRIVERS
from ...errors import InputError
from ..options import MethodOptions, Option, OptionSet

FRAMES = ("auto", "body", "system")
AGGREGATE_OVER = ("instant", "member")
ON_OFF = ("on", "off")
#: the EQSL's options, declared once (casmbs.methods.options)
OPTIONS = OptionSet("eqsl", (
    Option("eqsl_frame", "choice", "auto", "body (the paper's frames, Eq. 24), system (the whole mechanism, drives "
           "frozen) or auto (body where its Eq. 24 chain reproduces the start's simulation)", choices=FRAMES),
    Option("eq19", "choice", "ratio_of_sums", "reading of Eq. (19)", choices=esl.EQ19_READINGS),
    Option("epsilon", "float", 0.01, "Eq. (19) threshold (paper: 0.01)", minimum=0, exclusive=True),
    Option("max_cycles", "int", 30, "static problems at most", minimum=1),
    Option("stiffness", "choice", "reference", "state of K_t: reference (undeformed), initial_static (body: t = 0) "
           "or dynamic (system: each instant's simulated configuration)",
           choices=("reference", "initial_static", "dynamic")),
    Option("static_driver", "choice", "auto", "the static multi-load-case problem's solver: ipopt (the full NLP, "
           "exact Hessian), mma (the reduced problem, exact gradients of the static responses) or auto (ipopt "
           "up to the nested method's 100 design variables and 3e5 nodes of the measure's graph over the load "
           "cases, mma above either); max_iter and the result's inner iterations are MMA's with mma", choices=DRIVERS),
    Option("static_fallback", "switch", "on", "a failed static problem re-solved by MMA on the reduced problem "
           "(elastic: an unattainable static limit gives the least-excess design, which the next pass simulates); "
           "off: the cycle stops there"),
    Option("max_iter", "int", 500, "Ipopt iterations per static problem", minimum=1),
    Option("tol", "float", 1e-8, "Ipopt tol of the static problem", minimum=0, exclusive=True),
    Option("kkt", "switch", "on", "KKT check of the final design against the dynamic problem"),
    Option("feasible_end", "switch", "on", "past an infeasible Eq. (19) fixed point: a tightened static limit "
           "until a simulated design meets the limit"),
    Option("feasibility_tol", "float", 1e-3, "relative excess over the limit still feasible (the solve job's)"),
    Option("feasible_cycles", "int", 5, "static problems of the feasible end at most", minimum=1),
    Option("aggregate", "choice", "none", "system frame: the static problem's values of each load case aggregated "
           "(KS or p-norm; none: every value a constraint)", choices=("none", "ks", "pnorm")),
    Option("ks_rho", "float", None, "KS parameter of aggregate=ks (unset: 100)"),
    Option("pnorm_p", "float", None, "p-norm exponent of aggregate=pnorm (unset: 20)"),
    Option("aggregate_over", "choice", "instant", "what one aggregate covers, within each load case: instant (all "
           "its values) or member (each of the formulation's groups)", choices=AGGREGATE_OVER),
    Option("polish", "switch", "off", "certificate: the nested method from the EQSL design "
           "(its options: `polish.<name>=<value>`)"),
), label="eqsl option")
DEFAULTS = OPTIONS.defaults()
#: ``extra["kkt"]`` with ``kkt=off``: present, so that the solve job (casmbs.report.solve_job) does not run its own
#: check either (before, ``kkt=off`` skipped only the cycle's check, and the job ran the same check after it)
KKT_SKIPPED = {"skipped": "eqsl option kkt=off: no KKT check of the final design"}
#: option prefix of the nested method's options for the polish, e.g. ``polish.max_iter=30``
DECLARED = MethodOptions("eqsl", "the paper's EQSL cycle: ESLs from the reference stiffness, a static multi-load-case "
                         "NLP per cycle (Ipopt, or MMA with adjoint gradients above 100 design variables), the Eq. "
                         "(19) stop; per body (Eq. 24, the chain derived from the bodies when none is declared) or system-level (any measure, stresses too); a feasible end past an "
                         "infeasible fixed point (feasible_end=off: the paper's plain cycle), and with polish=on a "
                         "certificate",
                         (OPTIONS,), passthrough="`polish.<name>=<value>`: the nested method's options for the "
                                                 "polish (with polish=on)")
DECLARED_POLISHED = MethodOptions("eqsl+nested", "the EQSL (with its feasible end), then the nested method from "
                                  "its design, one method with one history; returns the polished design "
                                  "(result.json field certificate: the mass gap)",
                                  (OPTIONS,), passthrough=DECLARED.passthrough)

def parse_options(options: dict) -> dict:
    """Method options from ``--solver-option`` strings (:data:`OPTIONS`; ``polish.<name>`` kept for the
    nested polish in ``polish_options``); unknown names are errors."""
    given = dict(options or {})
    polish = {k[len(POLISH_PREFIX):]: given.pop(k) for k in list(given)
              if k.startswith(POLISH_PREFIX) and len(k) > len(POLISH_PREFIX)}
    out = OPTIONS.parse(given)
    out["polish_options"] = polish
    if not (np.isfinite(out["feasibility_tol"]) and out["feasibility_tol"] >= 0):
        raise InputError(f"eqsl option 'feasibility_tol': must be a relative tolerance >= 0, got "
                         f"{out['feasibility_tol']!r}")
    out["aggregation"] = _aggregation(out, given)
    if polish and out["polish"] == "off":
        raise InputError(f"eqsl options {sorted(POLISH_PREFIX + k for k in polish)}: only with polish=on")
    return out


def _aggregation(out: dict, given: dict):
    """The static problem's :class:`~casmbs.design.aggregation.Aggregation` (within each load case), or None."""
    from ...design.aggregation import Aggregation
    method = out["aggregate"]
    for name, needs in (("ks_rho", "ks"), ("pnorm_p", "pnorm")):
        if name in given and method != needs:
            raise InputError(f"eqsl option {name!r}: only with aggregate={needs}, got aggregate={method!r}")
    if "aggregate_over" in given and method == "none":
        raise InputError("eqsl option 'aggregate_over': only with aggregate=ks or aggregate=pnorm")
    if method == "none":
        return None
    par = out["ks_rho"] if method == "ks" else out["pnorm_p"]
    return Aggregation(method, None if par is None else float(par), False, out["aggregate_over"]).validate()
