"""The spatial user section: section properties given by a function of its parameters.

``function(p) -> dict`` with the keys :data:`USER_OUTPUTS` (see :class:`UserSection3D`; the properties'
meanings and units in :mod:`casmbs.fem.sections3d`, which re-exports it), evaluated on floats or CasADi
symbols. Its values are checked numerically: every parameter > 0, every stiffness and ``rhoA`` > 0
(the ``rhoJ`` >= 0), the bounds at both corners (the checks shared with the planar user section:
:mod:`casmbs.fem.section_user_base`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from ..errors import InputError
from .section_user_base import UserSectionBase


USER_OUTPUTS = ("EA", "GJ", "EIy", "EIz", "GAy", "GAz", "rhoA", "rhoJx", "rhoJy", "rhoJz")


@dataclass(frozen=True)
class UserSection3D(UserSectionBase):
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

    OUTPUTS = USER_OUTPUTS
    ZERO_OK = ("rhoJx", "rhoJy", "rhoJz")
    FUNCTION_NAME = "user_section3d"

    def validate_extra(self, where: str) -> None:
        for i, pt in enumerate(self.stress_point_list):
            if len(pt) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in pt):
                raise InputError(f"{where}: stress point {i} must be (y, z, k_T), three numbers, got {pt!r}")

    def validate(self, name: str = "section") -> None:
        super().validate(name)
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
