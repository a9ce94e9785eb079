"""The design side of a model: design variables, the objective, and each beam's section parameters.

A mixin, :class:`ModelDesign`, because the planar :class:`~casmbs.fem.model.Model` and the
:class:`~casmbs.fem.model3d.SpatialModel` share it unchanged: it reads only ``beams``,
``design_variables``, ``objective`` and ``design_map``, none of which depends on the dimension.

Design variables (:class:`DesignVariable`, ``add_design_variable``) are named, in declared order
(the order of the design vector, SI), each with a unit, bounds, start and scale; a beam's section
parameters (:mod:`casmbs.fem.sections`) are fixed numbers (m) or design-variable names, and one
variable may size several beams. With a design filter (``design_map``, a square sparse ``W``) the
sections see the mapped design: the value of variable ``i`` is ``sum_j W_ij d_j``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca

from ..errors import InputError
from .sections import TubeSection


def validate_design(names, design):
    """A design vector (SI) with one positive finite value per design variable.

    ``names``: the design-variable names, or a :class:`Model` (then the messages
    name each variable's quantity, e.g. "wall thickness"; see :meth:`Model.check_design`).
    """
    if hasattr(names, "check_design"):     # a Model, or a SpatialModel (casmbs.fem.model3d)
        return names.check_design(design)
    return _positive_vector(names, design, lambda name: "outer diameter")


def _positive_vector(names, design, quantity):
    """``design`` as a float vector of one finite value > 0 per name; ``quantity(name)`` words the error."""
    import numpy as np

    d = np.atleast_1d(np.asarray(design, dtype=float))
    if d.shape != (len(names),):
        raise InputError(f"design: expected {len(names)} values ({', '.join(names)}), got {d.size}: "
                         f"{[float(x) for x in d.ravel()]}")
    for name, val in zip(names, d):
        if not (math.isfinite(val) and val > 0):
            raise InputError(f"design {name!r}: {quantity(name)} must be > 0 m, got {float(val)!r}")
    return d


#: units of design variables and their factor to SI (value_SI = factor * value)
UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "-": 1.0, "": 1.0}


@dataclass(frozen=True)
class DesignVariable:
    """A named design variable: bounds, start and scale in its ``unit`` (``factor`` to SI).

    ``unit`` None: the unit of the design problem (``DesignProblem.design_unit``, mm by
    default); ``factor`` None: from :data:`UNITS`. ``scale`` is a typical magnitude
    for optimizers (default: the upper bound). Any of lower, upper, start may be
    None when the design problem gives them.
    """

    name: str
    lower: float | None = None
    upper: float | None = None
    start: float | None = None
    unit: str | None = None
    scale: float | None = None
    factor: float | None = None

    def to_si(self, default_factor: float | None = None) -> float | None:
        """The factor value_SI / value (None if the unit is left to the problem and no default)."""
        if self.factor is not None:
            return float(self.factor)
        if self.unit is None:
            return default_factor
        return UNITS[self.unit]

    def validate(self) -> None:
        where = f"design variable {self.name!r}"
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in ",= "):
            raise InputError(f"{where}: name must be a non-empty string without ',', '=' or spaces")
        if self.factor is not None and not (isinstance(self.factor, (int, float)) and self.factor > 0):
            raise InputError(f"{where}: factor to SI must be > 0, got {self.factor!r}")
        if self.factor is None and self.unit is not None and self.unit not in UNITS:
            raise InputError(f"{where}: unknown unit {self.unit!r} (known: {', '.join(repr(u) for u in UNITS)}; "
                             f"or give factor= to SI)")
        unit = "" if self.unit is None else f" {self.unit}"
        for key in ("lower", "upper", "start", "scale"):
            val = getattr(self, key)
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val)):
                raise InputError(f"{where}: {key} must be a finite number, got {val!r}")
        if self.lower is not None and not self.lower > 0:
            raise InputError(f"{where}: lower bound must be > 0{unit}, got {self.lower:g}{unit}")
        if self.lower is not None and self.upper is not None and not self.lower < self.upper:
            raise InputError(f"{where}: lower bound {self.lower:g}{unit} must be < upper bound {self.upper:g}{unit}")
        if self.start is not None:
            lo = -math.inf if self.lower is None else self.lower
            up = math.inf if self.upper is None else self.upper
            if not lo <= self.start <= up:
                raise InputError(f"{where}: start {self.start:g}{unit} is outside its bounds "
                                 f"[{self.lower}, {self.upper}]{unit}")
        if self.scale is not None and not self.scale > 0:
            raise InputError(f"{where}: scale must be > 0{unit}, got {self.scale:g}{unit}")


class ModelDesign:
    """Design variables, objective and section parameters (see the module docstring); the class using it
    has the fields ``beams``, ``design_variables``, ``objective`` and ``design_map``."""

    def add_design_variable(self, name: str, lower=None, upper=None, start=None, unit=None, scale=None,
                            factor=None) -> DesignVariable:
        """Declare a design variable; bounds, start and scale in ``unit`` (see :class:`DesignVariable`)."""
        if name in self.design_variables:
            raise InputError(f"design variable {name!r}: defined twice")
        var = DesignVariable(name, lower, upper, start, unit, scale, factor)
        var.validate()
        self.design_variables[name] = var
        return var

    @property
    def design_names(self) -> list:
        """Design-variable names in declared order (the order of the design vector)."""
        return list(self.design_variables)

    def set_objective(self, function: Callable, description: str = "user objective") -> None:
        """Declare the objective to minimize: ``function(v, mass) -> CasADi scalar``, ``v`` the design
        variables by name (CasADi symbols, SI), ``mass`` the mass of the designable beams (kg). Default
        (never set): that mass."""
        if not callable(function):
            raise InputError(f"objective: expected a callable (v, mass) -> CasADi scalar, got {function!r}")
        self.objective = (function, str(description))

    def _check_objective(self) -> None:
        if self.objective is None:
            return
        fn, desc = self.objective
        v = {n: ca.SX.sym(n) for n in self.design_names}
        try:
            val = fn(v, ca.SX.sym("mass"))
        except Exception as exc:  # noqa: BLE001 - re-raised with the item's name
            raise InputError(f"objective {desc!r}: fails on CasADi symbols: {exc.__class__.__name__}: {exc}") from exc
        if not (isinstance(val, (ca.SX, int, float)) and ca.SX(val).numel() == 1):
            raise InputError(f"objective {desc!r}: must return a CasADi scalar, got {val!r}")
        free = set(ca.symvar(ca.SX(val))) if isinstance(val, ca.SX) else set()
        known = {e.name() for e in v.values()} | {"mass"}
        if any(e.name() not in known for e in free):
            raise InputError(f"objective {desc!r}: uses symbols other than the design variables and the mass")

    # -- section parameters and design variables --------------------------
    def beam_parameters(self, beam: Beam) -> dict:
        """{section parameter: number (m) or design-variable name} of ``beam``, in the section's order."""
        sec = beam.section
        where = f"beam {beam.name!r}"
        params = [p for p, _ in sec.PARAMETERS]
        given = dict(sec.bindings())
        free = [p for p in params if p not in given]
        extra = {}
        if isinstance(beam.design, str):
            if len(free) != 1:
                raise InputError(f"{where}: design={beam.design!r} names one variable, but the section "
                                 f"{_kind(sec)} leaves {len(free)} parameters free ({', '.join(free) or 'none'}); "
                                 f"give design={{parameter: name, ...}}")
            extra[free[0]] = beam.design
        elif isinstance(beam.design, dict):
            extra.update(beam.design)
        elif beam.design is not None:
            raise InputError(f"{where}: design must be a design-variable name or a dict, got {beam.design!r}")
        if beam.diameter is not None:
            if "d" in extra:
                raise InputError(f"{where}: give exactly one of design= or diameter=")
            extra["d"] = beam.diameter
        for p, val in extra.items():
            if p not in params:
                raise InputError(f"{where}: section {_kind(sec)} has no parameter {p!r} "
                                 f"(parameters: {', '.join(params)})")
            if p in given:
                raise InputError(f"{where}: parameter {p!r} given twice (section: {given[p]!r}, beam: {val!r})")
            given[p] = val
        missing = [p for p in params if p not in given]
        if missing:
            if isinstance(sec, TubeSection):
                raise InputError(f"{where}: give exactly one of design= or diameter=")
            raise InputError(f"{where}: section {_kind(sec)} parameter {missing[0]!r} not given (set it in the "
                             f"section or with design={{{missing[0]!r}: ...}})")
        return {p: given[p] for p in params}

    def _check_beam_parameters(self, beam: Beam) -> None:
        bound = self.beam_parameters(beam)
        where = f"beam {beam.name!r}"
        desc = dict(beam.section.PARAMETERS)
        for p, val in bound.items():
            if isinstance(val, str):
                if val not in self.design_variables:
                    raise InputError(f"{where}: unknown design variable {val!r} for {desc[p]} {p} "
                                     f"(known: {', '.join(self.design_names) or 'none'})")
            elif not (isinstance(val, (int, float)) and not isinstance(val, bool)):
                raise InputError(f"{where}: {desc[p]} must be a number (m) or a design-variable name, got {val!r}")
        if not any(isinstance(v, str) for v in bound.values()):
            beam.section.check_values(bound, where)
            return
        for p, val in bound.items():
            if not isinstance(val, str) and not (math.isfinite(val) and val > 0):
                raise InputError(f"{where} ({_kind(beam.section)}): {desc[p]} must be > 0 m, got {val!r}")

    def design_quantity(self, name: str) -> str:
        """What a design variable sizes, e.g. "outer diameter" (its first linked parameter)."""
        for b in self.beams:
            try:
                bound = self.beam_parameters(b)
            except InputError:
                continue
            for p, val in bound.items():
                if val == name:
                    return dict(b.section.PARAMETERS)[p]
        return "value"

    def beam_values(self, beam: Beam, design, mapped: bool = True) -> dict:
        """{parameter: value} of ``beam`` at ``design`` (SI vector in declared order, numbers or CasADi),
        through :attr:`design_map` where one is set: ``value = sum_j W_ij d_j`` for the variable ``i``.
        ``mapped=False``: ``design`` is already the mapped vector ``W d`` (``value = design[i]``)."""
        index = self._design_index()
        at = self._mapped if mapped else (lambda x, i: x[i])
        return {p: (at(design, index[v]) if isinstance(v, str) else v)
                for p, v in self.beam_parameters(beam).items()}

    def _design_index(self) -> dict:
        cached = getattr(self, "_index_cache", None)
        if cached is None or len(cached) != len(self.design_variables):
            cached = {name: i for i, name in enumerate(self.design_variables)}
            self._index_cache = cached
        return cached

    def _mapped(self, design, i: int):
        W = self.design_map
        if W is None:
            return design[i]
        cols = W.indices[W.indptr[i]:W.indptr[i + 1]]
        vals = W.data[W.indptr[i]:W.indptr[i + 1]]
        if len(cols) == 1 and cols[0] == i and vals[0] == 1.0:
            return design[i]
        if isinstance(design, (ca.SX, ca.MX, ca.DM)):
            return ca.dot(ca.DM(vals), design[[int(c) for c in cols]])
        import numpy as np
        return float(vals @ np.asarray(design, dtype=float)[cols])

    def check_design(self, design, sections: bool = False):
        """A design vector (SI, declared order): its length, every value finite and > 0; with
        ``sections``, also every beam's section at it (e.g. a wall below half the diameter)."""
        d = _positive_vector(self.design_names, design, self.design_quantity)
        if sections:
            for b in self.beams:
                v = {p: float(x) for p, x in self.beam_values(b, d).items()}
                b.section.check_values(v, f"beam {b.name!r} at this design")
        return d

    def check_bounds(self, lower, upper) -> None:
        """Design bounds (SI, declared order) admit a valid section on every beam."""
        for b in self.beams:
            self._check_beam_parameters(b)
            lo = {p: float(x) for p, x in self.beam_values(b, lower).items()}
            hi = {p: float(x) for p, x in self.beam_values(b, upper).items()}
            b.section.check_bounds(lo, hi, f"beam {b.name!r}")


def _kind(section) -> str:
    return getattr(section, "kind", type(section).__name__)
