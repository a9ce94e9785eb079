"""What the planar (:mod:`casmbs.fem.sections_user`) and the spatial (:mod:`casmbs.fem.sections3d_user`) user
sections share: a function of named parameters returning the section properties, its checks and its
numeric evaluation, written once for both.

A user section holds ``function``, ``params`` ({parameter: number or design-variable name}), ``E`` and
``name``; a subclass names its properties (:attr:`UserSectionBase.OUTPUTS`), those that may be zero
(``ZERO_OK``: the rotary inertias) and whether the function may return a tuple in that order. Its values are
checked numerically: every parameter > 0, every other property > 0, the bounds at both corners
(:func:`casmbs.fem.section_checks.check_user_corners`); every failure an InputError naming the section.
"""
from __future__ import annotations

import math

import casadi as ca

from ..errors import InputError
from .section_checks import check_user_corners, fmt, is_param, positive


class UserSectionBase:
    """The shared methods of a user section (a mixin of the frozen dataclasses ``UserSection`` and
    ``UserSection3D``, which declare the fields)."""

    OUTPUTS: tuple = ()
    ZERO_OK: tuple = ()          # properties that may be 0 (rotary inertias); every other one must be > 0
    TUPLE_RETURN = False         # the function may return a tuple in OUTPUTS order (else a dict)
    FUNCTION_NAME = "user_section"

    @property
    def kind(self) -> str:
        return self.name

    @property
    def PARAMETERS(self) -> tuple:  # noqa: N802 - the same attribute as the material sections
        return tuple((p, f"parameter {p!r}") for p in self.params)

    def bindings(self) -> dict:
        return dict(self.params)

    def _call(self, v: dict) -> dict:
        out = self.function(dict(v))
        names = ", ".join(self.OUTPUTS)
        if isinstance(out, dict):
            missing = [k for k in self.OUTPUTS if k not in out]
            if missing:
                raise InputError(f"{self.name}: function returns no {', '.join(missing)} (expected {names})")
            return {k: out[k] for k in self.OUTPUTS}
        if self.TUPLE_RETURN and isinstance(out, (tuple, list)) and len(out) == len(self.OUTPUTS):
            return dict(zip(self.OUTPUTS, out))
        expected = f"({names})" if self.TUPLE_RETURN else f"a dict with {names}"
        raise InputError(f"{self.name}: function must return {expected}, got {out!r}")

    def validate_extra(self, where: str) -> None:
        """The subclass's own field checks (before the function is called on symbols)."""

    def validate(self, name: str = "section") -> None:
        where = f"{name} ({self.name})"
        if not callable(self.function):
            raise InputError(f"{where}: function must be callable, got {self.function!r}")
        if not self.params:
            raise InputError(f"{where}: no parameters given")
        for p, val in self.params.items():
            if not is_param(val):
                raise InputError(f"{where}: parameter {p!r} must be a number (m) or the name of a design "
                                 f"variable, got {val!r}")
        if self.E is not None and not self.E > 0:
            raise InputError(f"{where}: E must be > 0 Pa or None, got {self.E!r}")
        self.validate_extra(where)
        sym = {p: ca.SX.sym(p) for p in self.params}
        try:
            for k, x in self._call(sym).items():
                if x is not None and ca.SX(x).numel() != 1:
                    raise ValueError(f"{k} is not a scalar")
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
            raise InputError(f"{where}: function fails on CasADi symbols: {exc}") from exc

    def _numeric(self, v: dict) -> dict:
        sym = {p: ca.SX.sym(p) for p in self.params}
        out = self._call(sym)
        keys = [k for k in self.OUTPUTS if out[k] is not None]
        f = ca.Function(self.FUNCTION_NAME, [sym[p] for p in self.params], [out[k] for k in keys])
        vals = f(*[float(v[p]) for p in self.params])
        vals = vals if isinstance(vals, (tuple, list)) else [vals]
        return {k: float(x) for k, x in zip(keys, vals)}

    def check_values(self, v: dict, where: str) -> None:
        where = f"{where} ({self.name})"
        positive(self, v, where)
        for k, val in self._numeric(v).items():
            zero_ok = k in self.ZERO_OK
            if not (math.isfinite(val) and (val >= 0 if zero_ok else val > 0)):
                raise InputError(f"{where}: {k} must be {'>=' if zero_ok else '>'} 0, got {val:g} at {fmt(v)}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        positive(self, lo, f"{where} ({self.name})", "lower bound of ")
        check_user_corners(self.check_values, lo, hi, where)
