"""The nested method on FFR bodies: the option ``ffr_basis`` and the evaluator that follows the design.

``ffr_basis=follow`` (the default on a problem with FFR bodies): at every design the bodies' bases are
recomputed there and the gradient carries the basis's derivative (:mod:`casmbs.design.basis_following`), so the
nested method optimizes the design's own reduced model. ``ffr_basis=fixed``: the problem's basis throughout
(its exact gradient is that of the fixed basis; the optimum is that basis's model's). On a problem without FFR
bodies the option is refused if it is given.
"""
from __future__ import annotations

from ..errors import InputError
from .options import Option

CHOICES = ("follow", "fixed")
DEFAULT = "follow"
OPTION = Option("ffr_basis", "choice", DEFAULT, "FFR bodies: the bases recomputed at every design, the gradient "
                "through the reduction (follow), or the problem's basis kept (fixed)", choices=CHOICES)


def follows(problem, own: dict, options: dict) -> bool:
    """Whether the nested solve follows the bases; bad combinations named before anything is built."""
    given = "ffr_basis" in (options or {})
    if not problem.model.ffr_bodies:
        if given:
            raise InputError(f"solver option 'ffr_basis': problem {problem.name!r} has no FFR bodies, got "
                             f"ffr_basis={own['ffr_basis']}")
        return False
    if own["ffr_basis"] != "follow":
        return False
    if own["checkpointing"].enabled:
        raise InputError(f"solver option 'checkpoint': not with ffr_basis=follow (got checkpoint="
                         f"{own['checkpoint']}); use checkpoint=off or ffr_basis=fixed")
    if own["sensitivity"] == "adjoint" or (own["aggregation"] is not None and "forward" in (own["gradients"],
                                                                                           own["sensitivity"])):
        forced = f"sensitivity={own['sensitivity']}" if own["sensitivity"] else f"gradients={own['gradients']}"
        raise InputError(f"solver option 'ffr_basis': the basis following the design is carried by the discrete "
                         f"adjoint and, without aggregation, by the forward recursion; got {forced}"
                         f"{' with aggregate=' + own['aggregate'] if own['aggregation'] is not None else ''} "
                         f"(or give ffr_basis=fixed)")
    return True


def following(ev, problem, formulation, aggregation) -> FollowingBasis:
    """The evaluator ``ev`` of the fixed basis replaced by one whose bases follow the design."""
    from ..design.basis_following import FollowingBasis   # lazy: FFR problems only
    return FollowingBasis(problem, formulation, aggregation, base=ev)
