"""The spatial user section: section properties given by a function of its parameters.

``function(p) -> dict`` with the keys :data:`USER_OUTPUTS` (see :class:`UserSection3D`; the properties'
meanings and units in :mod:`casmbs.fem.sections3d`, which re-exports it), evaluated on floats or CasADi
symbols. Its values are checked numerically: every parameter > 0, every stiffness and ``rhoA`` > 0
(the ``rhoJ`` >= 0), the bounds at both corners (:func:`casmbs.fem.section_checks.check_user_corners`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca

from ..errors import InputError
from .section_checks import check_user_corners
from .section_checks import fmt as _fmt, is_param as _is_param, num as _num


USER_OUTPUTS = ("EA", "GJ", "EIy", "EIz", "GAy", "GAz", "rhoA", "rhoJx", "rhoJy", "rhoJz")


@dataclass(frozen=True)
class UserSection3D:
    """A section given by a function of its parameters.

    ``function(p) -> dict`` with the keys :data:`USER_OUTPUTS` (``GAy``, ``GAz`` = kappa G A along y, z
    in N, None for Euler-Bernoulli), ``p`` a dict {parameter: float or CasADi symbol}. ``params``:
    {parameter: number or design-variable name}, each > 0. ``E`` [Pa] (optional) gives ``A = EA/E``,
    ``Iy = EIy/E``, ``Iz = EIz/E`` for the stresses (NaN without); ``stress_point_list``: [(y, z, k_T)] in m,
    m, 1/m^3 (``tau = k_T T``).
    """

    function: Callable
    params: dict = field(default_factory=dict)
    E: float | None = None
    stress_point_list: tuple = ()
    name: str = "UserSection3D"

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
        if not isinstance(out, dict):
            raise InputError(f"{self.name}: function must return a dict with {', '.join(USER_OUTPUTS)}, got {out!r}")
        missing = [k for k in USER_OUTPUTS if k not in out]
        if missing:
            raise InputError(f"{self.name}: function returns no {', '.join(missing)} "
                             f"(expected {', '.join(USER_OUTPUTS)})")
        return {k: out[k] for k in USER_OUTPUTS}

    def validate(self, name: str = "section") -> None:
        where = f"{name} ({self.name})"
        if not callable(self.function):
            raise InputError(f"{where}: function must be callable, got {self.function!r}")
        if not self.params:
            raise InputError(f"{where}: no parameters given")
        for p, val in self.params.items():
            if not _is_param(val):
                raise InputError(f"{where}: parameter {p!r} must be a number (m) or the name of a design "
                                 f"variable, got {val!r}")
        if self.E is not None and not self.E > 0:
            raise InputError(f"{where}: E must be > 0 Pa or None, got {self.E!r}")
        for i, pt in enumerate(self.stress_point_list):
            if len(pt) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in pt):
                raise InputError(f"{where}: stress point {i} must be (y, z, k_T), three numbers, got {pt!r}")
        sym = {p: ca.SX.sym(p) for p in self.params}
        try:
            out = self._call(sym)
            for k, x in out.items():
                if x is not None and ca.SX(x).numel() != 1:
                    raise ValueError(f"{k} is not a scalar")
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
            raise InputError(f"{where}: function fails on CasADi symbols: {exc}") from exc
        values = self.bindings()
        if all(not isinstance(x, str) for x in values.values()):
            self.check_values(values, name)

    def evaluate(self, v: dict) -> dict:
        out = self._call(v)
        nan = float("nan")
        E = self.E
        return dict(EA=out["EA"], GJ=out["GJ"], EIy=out["EIy"], EIz=out["EIz"],
                    c_shear_y=0.0 if out["GAy"] is None else 1.0 / out["GAy"],
                    c_shear_z=0.0 if out["GAz"] is None else 1.0 / out["GAz"],
                    rhoA=out["rhoA"], rhoJx=out["rhoJx"], rhoJy=out["rhoJy"], rhoJz=out["rhoJz"],
                    A=nan if E is None else out["EA"] / E, Iy=nan if E is None else out["EIy"] / E,
                    Iz=nan if E is None else out["EIz"] / E, J=nan, I=nan if E is None else out["EIz"] / E,
                    c=max((abs(y) for y, _, _ in self.stress_point_list), default=nan))

    def stress_points(self, v) -> list:
        return [tuple(float(x) for x in pt) for pt in self.stress_point_list]

    def _numeric(self, v: dict) -> dict:
        sym = {p: ca.SX.sym(p) for p in self.params}
        out = self._call(sym)
        keys = [k for k in USER_OUTPUTS if out[k] is not None]
        f = ca.Function("user_section3d", [sym[p] for p in self.params], [out[k] for k in keys])
        vals = f(*[float(v[p]) for p in self.params])
        vals = vals if isinstance(vals, (tuple, list)) else [vals]
        return {k: float(x) for k, x in zip(keys, vals)}

    def check_values(self, v: dict, where: str) -> None:
        where = f"{where} ({self.name})"
        for p, val in v.items():
            if not (math.isfinite(val) and val > 0):
                raise InputError(f"{where}: parameter {p!r} must be > 0 m, got {_num(val)!r}")
        for k, val in self._numeric(v).items():
            ok = val >= 0 if k.startswith("rhoJ") else val > 0
            if not (math.isfinite(val) and ok):
                raise InputError(f"{where}: {k} must be {'>=' if k.startswith('rhoJ') else '>'} 0, got {val:g} "
                                 f"at {_fmt(v)}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        check_user_corners(self.check_values, lo, hi, where)
