"""The planar user section: section properties given by a function of its parameters.

``function(p) -> (EA, EI, GA_s, rhoA, rhoI, c)`` (see :class:`UserSection`; the properties' meanings
and units in :mod:`casmbs.fem.sections`, which re-exports it), evaluated on floats or CasADi symbols,
so that every property is differentiable in the parameters. Its values are checked numerically:
every parameter > 0, every stiffness and mass > 0 (``rhoI >= 0``), the bounds at both corners
(:func:`casmbs.fem.section_checks.check_user_corners`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca

from ..errors import InputError
from .section_checks import check_user_corners, positive
from .section_checks import fmt as _fmt, is_param as _is_param

USER_OUTPUTS = ("EA", "EI", "GA_s", "rhoA", "rhoI", "c")


@dataclass(frozen=True)
class UserSection:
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

    @property
    def kind(self) -> str:
        return self.name

    @property
    def PARAMETERS(self) -> tuple:  # noqa: N802 - the same attribute as the classes above
        return tuple((p, f"parameter {p!r}") for p in self.params)

    def bindings(self) -> dict:
        return dict(self.params)

    def _call(self, v: dict) -> dict:
        out = self.function(dict(v))
        if isinstance(out, dict):
            missing = [k for k in USER_OUTPUTS if k not in out]
            if missing:
                raise InputError(f"{self.name}: function returns no {', '.join(missing)} "
                                 f"(expected {', '.join(USER_OUTPUTS)})")
            return {k: out[k] for k in USER_OUTPUTS}
        if not isinstance(out, (tuple, list)) or len(out) != len(USER_OUTPUTS):
            raise InputError(f"{self.name}: function must return ({', '.join(USER_OUTPUTS)}), got {out!r}")
        return dict(zip(USER_OUTPUTS, out))

    def validate(self, name: str = "section") -> None:
        if not callable(self.function):
            raise InputError(f"{name} ({self.name}): function must be callable, got {self.function!r}")
        if not self.params:
            raise InputError(f"{name} ({self.name}): no parameters given")
        for p, val in self.params.items():
            if not _is_param(val):
                raise InputError(f"{name} ({self.name}): parameter {p!r} must be a number (m) or the name of a "
                                 f"design variable, got {val!r}")
        if self.E is not None and not self.E > 0:
            raise InputError(f"{name} ({self.name}): E must be > 0 Pa or None, got {self.E!r}")
        t = self.tau_factor
        if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0):
            raise InputError(f"{name} ({self.name}): tau_factor must be > 0 or None, got {t!r}")
        sym = {p: ca.SX.sym(p) for p in self.params}
        try:
            out = self._call(sym)
            for k, x in out.items():
                if x is not None and ca.SX(x).numel() != 1:
                    raise ValueError(f"{k} is not a scalar")
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
            raise InputError(f"{name} ({self.name}): function fails on CasADi symbols: {exc}") from exc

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

    def _numeric(self, v: dict) -> dict:
        sym = {p: ca.SX.sym(p) for p in self.params}
        out = self._call(sym)
        keys = [k for k in USER_OUTPUTS if out[k] is not None]
        f = ca.Function("user_section", [sym[p] for p in self.params], [out[k] for k in keys])
        vals = f(*[float(v[p]) for p in self.params])
        vals = vals if isinstance(vals, (tuple, list)) else [vals]
        return {k: float(x) for k, x in zip(keys, vals)}

    def check_values(self, v: dict, where: str) -> None:
        where = f"{where} ({self.name})"
        positive(self, v, where)
        out = self._numeric(v)
        for k, val in out.items():
            ok = val >= 0 if k == "rhoI" else val > 0
            if not (math.isfinite(val) and ok):
                raise InputError(f"{where}: {k} must be {'>=' if k == 'rhoI' else '>'} 0, got {val:g} "
                                 f"at {_fmt(v)}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        positive(self, lo, f"{where} ({self.name})", "lower bound of ")
        check_user_corners(self.check_values, lo, hi, where)
