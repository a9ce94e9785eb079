"""The parameter checks shared by the planar (:mod:`casmbs.fem.sections`) and the spatial
(:mod:`casmbs.fem.sections3d`) sections, written once for both.

A section parameter (a dimension in m) is a fixed number or the name of a design variable
(:func:`is_param`). For numeric values a section checks that every parameter is finite and > 0 and
that its own conditions hold (a wall thinner than half the section: ``_violations``); for the bounds
of its design variables it checks that the box ``[lo, hi]`` holds at least one valid section:

* a material section (:class:`ParametricSection`) tests the most favourable corner, every ``THIN``
  parameter (a wall) at its lower bound and every other one at its upper bound, and refuses the box
  if that corner fails; if the least favourable corner fails the box also holds invalid sections,
  which is logged (the optimizer does not enforce those conditions);
* a user section (:func:`check_user_corners`) tests the lower and the upper corner: refused if both
  fail, logged if one does.

Every failure is an :class:`~casmbs.errors.InputError` naming the item (``where``), the section
kind and the value, before any build.
"""
from __future__ import annotations

import logging
import math

from ..errors import InputError

log = logging.getLogger(__name__)


def num(x):
    """``x`` as a float when it is a number (or a 0-d array, a CasADi DM), else unchanged (for messages)."""
    return float(x) if isinstance(x, (int, float)) or hasattr(x, "__float__") else x


def is_param(x) -> bool:
    """A section parameter: a design-variable name, or a number (m) that is not a bool."""
    return isinstance(x, str) or (isinstance(x, (int, float)) and not isinstance(x, bool))


def fmt(v: dict) -> str:
    """``"d = 0.05 m, t = 0.005 m"`` of parameter values ``v`` (m)."""
    return ", ".join(f"{k} = {num(x):g} m" for k, x in v.items())


def positive(section, v: dict, where: str, what: str = "") -> None:
    """InputError naming the first parameter of ``section.PARAMETERS`` whose value in ``v`` is not finite and
    > 0 (``what``: e.g. "lower bound of ")."""
    for p, desc in section.PARAMETERS:
        val = v[p]
        if not (math.isfinite(val) and val > 0):
            raise InputError(f"{where}: {what}{desc} must be > 0 m, got {num(val)!r}")


def check_parameter_types(section, name: str) -> None:
    """InputError unless every parameter ``section`` fixes is a number (m) or a design-variable name."""
    for p, desc in section.PARAMETERS:
        val = getattr(section, p)
        if val is not None and not is_param(val):
            raise InputError(f"{name} ({section.kind}): {desc} {p} must be a number (m) or the name of a "
                             f"design variable, got {val!r}")


def check_user_corners(check_values, lo: dict, hi: dict, where: str) -> None:
    """A user section's bounds: ``check_values(corner, where)`` at the lower and the upper corner; InputError
    if both fail, a logged warning if one does."""
    errors = []
    for corner in (lo, hi):
        try:
            check_values(corner, where)
        except InputError as exc:
            errors.append(str(exc))
    if len(errors) == 2:
        raise InputError(f"{errors[0]} (and at the upper bounds: {errors[1]})")
    if errors:
        log.warning("%s; the optimizer does not enforce it", errors[0])


class ParametricSection:
    """Shared behaviour of the material sections, planar and spatial: dataclasses with a ``material``, a
    ``shear_factor`` and one field per entry of ``PARAMETERS`` ((name, description) pairs).

    A subclass gives ``_positive(v, where, what="")`` (the positivity check, worded for its family) and,
    when it has conditions of its own, ``_violations(v) -> [text]``.
    """

    PARAMETERS: tuple = ()
    #: parameters whose *small* values make a valid section (a wall); the others' large values do
    THIN: tuple = ()

    @property
    def kind(self) -> str:
        return type(self).__name__

    def bindings(self) -> dict:
        """{parameter: number (m) or design-variable name} for the parameters this section fixes."""
        return {p: getattr(self, p) for p, _ in self.PARAMETERS if getattr(self, p) is not None}

    def _positive(self, v: dict, where: str, what: str = "") -> None:
        raise NotImplementedError

    def check_values(self, v: dict, where: str) -> None:
        """Numeric values (m) of every parameter: each > 0 and the section's own conditions."""
        self._positive(v, where)
        for text in self._violations(v):
            raise InputError(f"{where} ({self.kind}): {text}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        """Bounds (m) of every parameter (fixed ones have lo = hi): every lower bound > 0 and
        at least one valid section in the box; a box that also holds invalid sections is logged."""
        self._positive(lo, where, "lower bound of ")
        best = {p: (lo[p] if p in self.THIN else hi[p]) for p, _ in self.PARAMETERS}
        worst = {p: (hi[p] if p in self.THIN else lo[p]) for p, _ in self.PARAMETERS}
        bad = self._violations(best)
        if bad:
            raise InputError(f"{where} ({self.kind}): the bounds admit no valid section: at the most favourable "
                             f"corner {fmt(best)}, {bad[0]}")
        bad = self._violations(worst)
        if bad:
            log.warning("%s (%s): the design bounds also hold invalid sections (at %s: %s); the optimizer "
                        "does not enforce this condition", where, self.kind, fmt(worst), bad[0])

    def _violations(self, v: dict) -> list:
        return []
