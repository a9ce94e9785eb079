"""The planar user section: section properties given by a function of its parameters.

``function(p) -> (EA, EI, GA_s, rhoA, rhoI, c)`` (see :class:`UserSection`; the properties' meanings
and units in :mod:`casmbs.fem.sections`, which re-exports it), evaluated on floats or CasADi symbols,
so that every property is differentiable in the parameters. Its values are checked numerically:
every parameter > 0, every stiffness and mass > 0 (``rhoI >= 0``), the bounds at both corners
(the checks shared with the spatial user section: :mod:`casmbs.fem.section_user_base`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from ..errors import InputError
from .section_user_base import UserSectionBase

USER_OUTPUTS = ("EA", "EI", "GA_s", "rhoA", "rhoI", "c")


@dataclass(frozen=True)
class UserSection(UserSectionBase):
    """A section given by a function of its parameters.

    ``function(p) -> (EA, EI, GA_s, rhoA, rhoI, c)`` (a tuple, or a dict with these
    keys), where ``p`` is a dict {parameter: value} of floats or CasADi symbols;
    ``GA_s = kappa G A`` [N], None for Euler-Bernoulli. ``params``: {parameter:
    number or design-variable name}; every parameter must be > 0. ``E`` [Pa]
    (optional) gives ``A = EA/E`` and ``I = EI/E`` for stress recovery (NaN without);
    ``tau_factor`` (optional, > 0) the shear stress factor ``k_tau = tau_max A / V``
    (:meth:`shear_stress_factor`; NaN without).
    """

    function: Callable
    params: dict = field(default_factory=dict)
    E: float | None = None
    name: str = "UserSection"
    tau_factor: float | None = None

    OUTPUTS = USER_OUTPUTS
    ZERO_OK = ("rhoI",)
    TUPLE_RETURN = True

    def validate_extra(self, where: str) -> None:
        t = self.tau_factor
        if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0):
            raise InputError(f"{where}: tau_factor must be > 0 or None, got {t!r}")

    def evaluate(self, v: dict) -> dict:
        out = self._call(v)
        GA = out["GA_s"]
        nan = float("nan")
        return dict(EA=out["EA"], EI=out["EI"], c_shear=0.0 if GA is None else 1.0 / GA, rhoA=out["rhoA"],
                    rhoI=out["rhoI"], c=out["c"], A=nan if self.E is None else out["EA"] / self.E,
                    I=nan if self.E is None else out["EI"] / self.E)

    def shear_stress_factor(self, v: dict):
        """The given ``tau_factor`` (NaN if none: the shear stress is not available)."""
        return float("nan") if self.tau_factor is None else float(self.tau_factor)
