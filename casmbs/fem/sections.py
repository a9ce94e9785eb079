"""Materials and cross-sections, as functions of their parameters (some of them design variables).

All section properties are written with plain arithmetic so that they accept
floats, numpy arrays and CasADi symbols alike: every parameter (a dimension in m)
can be symbolic and every property stays differentiable.

Every section gives, per unit length of the beam (SI units)::

    EA     axial stiffness                       [N]
    EI     bending stiffness about the axis normal to the plane of motion   [N m^2]
    c_shear = 1/(kappa G A)  shear compliance (0: Euler-Bernoulli)          [1/N]
    rhoA   mass per length                       [kg/m]
    rhoI   rotary inertia per length             [kg m]
    c      extreme fibre distance from the neutral axis, in the plane       [m]

and, for stress recovery (bending plus axial, the extreme fibre; transverse shear at
the neutral axis)::

    sigma_max = |N| / A + |M| c / I              [Pa]
    tau_max   = k_tau |V| / A                    [Pa]

with the shear stress factor ``k_tau = Q(0) A / (I b(0))`` of the section
(:meth:`shear_stress_factor`, Jourawski's ``tau(y) = V Q(y) / (I b(y))`` with ``Q(y)`` the
first moment about the neutral axis of the part beyond ``y`` and ``b(y)`` the width cut
at ``y``; its maximum is at the neutral axis for every section here). Closed forms, with
``m = d_i / d``::

    hollow circle  k_tau = 4/3 (1 + m + m^2) / (1 + m^2)    (m = 0: 4/3 solid; m -> 1: 2 thin wall)
    solid circle   k_tau = 4/3
    solid rectangle k_tau = 3/2
    hollow rectangle k_tau = Q A / (I 2 t),  Q = (b h^2 - b_i h_i^2) / 8  (two webs of thickness t)
    user section   the given ``tau_factor`` (NaN without: not available)

(For circles this is the engineering value, uniform across the cut: the elasticity
solution of the solid circle peaks at (3 + 2 nu) / (2 + 2 nu) = 1.38 for nu = 0.3,
Timoshenko & Goodier, Theory of Elasticity, sec. 122.)

Sections (``d`` outer diameter, ``t`` wall thickness, ``b`` width normal to the
plane of motion, ``h`` height in the plane of motion, all in m):

* :class:`TubeSection` (the robot's): hollow circle of outer diameter ``d``, wall
  ``t = wall_ratio d`` fixed; ``d`` is given by the beam (``design=`` or ``diameter=``)::

      d_i = (1 - 2 wall_ratio) d,  A = pi/4 (d^2 - d_i^2),  I = pi/64 (d^4 - d_i^4),  c = d/2

* :class:`HollowTube` (``d``, ``t`` independent, ``0 < t < d/2``)::

      d_i = d - 2 t,  A = pi/4 (d^2 - d_i^2),  I = pi/64 (d^4 - d_i^4),  c = d/2

* :class:`SolidCircle` (``d``)::

      A = pi/4 d^2,  I = pi/64 d^4,  c = d/2

* :class:`SolidRectangle` (``b``, ``h``; bending in the plane, about the axis of ``b``)::

      A = b h,  I = b h^3 / 12,  c = h/2

* :class:`HollowRectangle` (``b``, ``h``, wall ``t``, ``0 < t < min(b, h)/2``)::

      b_i = b - 2 t,  h_i = h - 2 t,  A = b h - b_i h_i,  I = (b h^3 - b_i h_i^3) / 12,  c = h/2

* :class:`UserSection`: ``function(params) -> (EA, EI, GA_s, rhoA, rhoI, c)`` of
  CasADi symbols, ``GA_s = kappa G A`` (None: Euler-Bernoulli).

For the material sections ``EA = E A``, ``EI = E I``, ``rhoA = rho A``, ``rhoI = rho I``.
Shear factor ``kappa`` (``shear_factor``): None (Euler-Bernoulli), a number, or
``"cowper"`` (Cowper, J. Appl. Mech. 33, 1966): solid circle
``6 (1 + nu) / (7 + 6 nu)``, solid rectangle ``10 (1 + nu) / (12 + 11 nu)``, hollow
tube :func:`tube_shear_factor` with ``m = d_i / d``.

Each parameter of a section (``d``, ``t``, ``b``, ``h``, or a user section's names)
is either a fixed number (m) or the name of a design variable of the model
(a string); :meth:`check_values` checks a set of numeric values and names the
offending one, :meth:`check_bounds` checks that design-variable bounds admit a
valid section.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca

from ..errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Material:
    """Linear elastic isotropic material. E [Pa], nu [-], rho [kg/m^3]."""

    E: float
    nu: float
    rho: float

    @property
    def G(self) -> float:
        """Shear modulus [Pa]."""
        return self.E / (2.0 * (1.0 + self.nu))

    def validate(self, name: str = "material") -> None:
        if not self.E > 0:
            raise InputError(f"{name}: Young modulus E must be > 0 Pa, got {self.E!r}")
        if not -1.0 < self.nu < 0.5:
            raise InputError(f"{name}: Poisson ratio nu must be in (-1, 0.5), got {self.nu!r}")
        if not self.rho > 0:
            raise InputError(f"{name}: density rho must be > 0 kg/m^3, got {self.rho!r}")


ALUMINIUM = Material(E=72e9, nu=0.3, rho=2700.0)
STEEL = Material(E=2.1e11, nu=0.3, rho=7850.0)


@dataclass(frozen=True)
class TubeSection:
    """Hollow circular tube parametrized by its outer diameter d [m].

    ``shear_factor`` None means Euler-Bernoulli (no shear flexibility); a number
    kappa gives Timoshenko shear compliance 1/(kappa G A).
    """

    material: Material = ALUMINIUM
    wall_ratio: float = 0.1
    shear_factor: float | None = None

    def validate(self, name: str = "section") -> None:
        self.material.validate(name + ".material")
        if not 0.0 < self.wall_ratio <= 0.5:
            raise InputError(f"{name}: wall_ratio must be in (0, 0.5], got {self.wall_ratio!r}")
        if self.shear_factor is not None and not self.shear_factor > 0:
            raise InputError(f"{name}: shear_factor must be > 0 or None, got {self.shear_factor!r}")

    @property
    def inner_ratio(self) -> float:
        return 1.0 - 2.0 * self.wall_ratio

    def area(self, d):
        """Cross-section area [m^2] for outer diameter d [m]."""
        return math.pi / 4.0 * (1.0 - self.inner_ratio**2) * d**2

    def inertia(self, d):
        """Second moment of area [m^4] for outer diameter d [m]."""
        return math.pi / 64.0 * (1.0 - self.inner_ratio**4) * d**4

    def properties(self, d) -> dict:
        """EA [N], EI [N m^2], c_shear = 1/(kappa G A) [1/N], rhoA [kg/m], rhoI [kg m]."""
        m = self.material
        A, I = self.area(d), self.inertia(d)
        c_shear = 0.0 if self.shear_factor is None else 1.0 / (self.shear_factor * m.G * A)
        return dict(EA=m.E * A, EI=m.E * I, c_shear=c_shear, rhoA=m.rho * A, rhoI=m.rho * I)

    # -- the common section interface (see _Section) ------------------------
    #: (parameter, description); the beam gives d (``design=`` or ``diameter=``)
    PARAMETERS = (("d", "outer diameter"),)

    def bindings(self) -> dict:
        return {}

    def evaluate(self, v: dict) -> dict:
        """:meth:`properties` of ``v["d"]`` with ``A``, ``I`` and ``c = d/2``."""
        d = v["d"]
        return dict(self.properties(d), A=self.area(d), I=self.inertia(d), c=d / 2.0)

    def shear_stress_factor(self, v: dict):
        """``k_tau = tau_max A / V`` at the neutral axis (:func:`tube_shear_stress_factor`, m fixed)."""
        return tube_shear_stress_factor(self.inner_ratio)

    def check_values(self, v: dict, where: str) -> None:
        _positive(self, v, where)

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        _positive(self, lo, where, "lower bound of ")


def tube_shear_stress_factor(inner_ratio):
    """Jourawski's factor ``k_tau = tau_max A / V`` of a hollow circle, ``m = d_i / d`` in [0, 1)::

        Q(0) = (d^3 - d_i^3) / 12,  b(0) = d - d_i,  k_tau = 4/3 (1 + m + m^2) / (1 + m^2)
    """
    m = inner_ratio
    return 4.0 / 3.0 * (1 + m + m**2) / (1 + m**2)


def tube_shear_factor(nu: float, inner_ratio: float) -> float:
    """Cowper's shear factor for a hollow circular tube, m = d_i / d."""
    m2 = inner_ratio**2
    return 6 * (1 + nu) * (1 + m2) ** 2 / ((7 + 6 * nu) * (1 + m2) ** 2 + (20 + 12 * nu) * m2)


def _positive(section, v: dict, where: str, what: str = "") -> None:
    for p, desc in section.PARAMETERS:
        val = v[p]
        if not (math.isfinite(val) and val > 0):
            raise InputError(f"{where}: {what}{desc} must be > 0 m, got {_num(val)!r}")


def _num(x):
    return float(x) if isinstance(x, (int, float)) or hasattr(x, "__float__") else x


def _is_param(x) -> bool:
    return isinstance(x, str) or (isinstance(x, (int, float)) and not isinstance(x, bool))


class _Section:
    """Shared behaviour of the material sections below (dataclasses with a ``material``,
    ``shear_factor`` and one field per entry of ``PARAMETERS``)."""

    PARAMETERS: tuple = ()
    #: parameters whose *small* values make a valid section (a wall); the others' large values do
    THIN: tuple = ()
    COWPER = True

    @property
    def kind(self) -> str:
        return type(self).__name__

    def bindings(self) -> dict:
        """{parameter: number (m) or design-variable name} for the parameters this section fixes."""
        return {p: getattr(self, p) for p, _ in self.PARAMETERS if getattr(self, p) is not None}

    def validate(self, name: str = "section") -> None:
        self.material.validate(name + ".material")
        k = self.shear_factor
        if k is not None and not (k == "cowper" and self.COWPER) and not (
                isinstance(k, (int, float)) and not isinstance(k, bool) and k > 0):
            allowed = "> 0, 'cowper' or None" if self.COWPER else "> 0 or None (no Cowper factor for this section)"
            raise InputError(f"{name} ({self.kind}): shear_factor must be {allowed}, got {k!r}")
        for p, desc in self.PARAMETERS:
            val = getattr(self, p)
            if val is not None and not _is_param(val):
                raise InputError(f"{name} ({self.kind}): {desc} {p} must be a number (m) or the name of a "
                                 f"design variable, got {val!r}")

    def check_values(self, v: dict, where: str) -> None:
        """Numeric values (m) of every parameter: each > 0 and the section's own conditions."""
        _positive(self, v, f"{where} ({self.kind})")
        for text in self._violations(v):
            raise InputError(f"{where} ({self.kind}): {text}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        """Bounds (m) of every parameter (fixed ones have lo = hi): every lower bound > 0 and
        at least one valid section in the box; a box that also holds invalid sections is logged."""
        _positive(self, lo, f"{where} ({self.kind})", "lower bound of ")
        best = {p: (lo[p] if p in self.THIN else hi[p]) for p, _ in self.PARAMETERS}
        worst = {p: (hi[p] if p in self.THIN else lo[p]) for p, _ in self.PARAMETERS}
        bad = self._violations(best)
        if bad:
            raise InputError(f"{where} ({self.kind}): the bounds admit no valid section: at the most favourable "
                             f"corner {_fmt(best)}, {bad[0]}")
        bad = self._violations(worst)
        if bad:
            log.warning("%s (%s): the design bounds also hold invalid sections (at %s: %s); the optimizer "
                        "does not enforce this condition", where, self.kind, _fmt(worst), bad[0])

    def _violations(self, v: dict) -> list:
        return []

    def _shear(self, A, kappa_cowper):
        k = self.shear_factor
        if k is None:
            return 0.0
        kappa = kappa_cowper if k == "cowper" else k
        return 1.0 / (kappa * self.material.G * A)

    def evaluate(self, v: dict) -> dict:
        """EA, EI, c_shear, rhoA, rhoI, c and A, I of the parameter values ``v`` (floats or CasADi)."""
        A, I, c = self.area(v), self.inertia(v), self.fibre(v)
        m = self.material
        return dict(EA=m.E * A, EI=m.E * I, c_shear=self._shear(A, self._cowper(v)), rhoA=m.rho * A,
                    rhoI=m.rho * I, c=c, A=A, I=I)

    def _cowper(self, v):
        return None


def _fmt(v: dict) -> str:
    return ", ".join(f"{k} = {_num(x):g} m" for k, x in v.items())


@dataclass(frozen=True)
class HollowTube(_Section):
    """Hollow circle, outer diameter ``d`` and wall thickness ``t`` independent (m or design names)."""

    material: Material = ALUMINIUM
    d: float | str | None = None
    t: float | str | None = None
    shear_factor: float | str | None = None

    PARAMETERS = (("d", "outer diameter"), ("t", "wall thickness"))
    THIN = ("t",)

    def _violations(self, v):
        if not v["t"] < v["d"] / 2:
            return [f"wall thickness t = {_num(v['t']):g} m must be < d/2 = {_num(v['d']) / 2:g} m "
                    f"(d = {_num(v['d']):g} m)"]
        return []

    def area(self, v):
        d, di = v["d"], v["d"] - 2 * v["t"]
        return math.pi / 4.0 * (d**2 - di**2)

    def inertia(self, v):
        d, di = v["d"], v["d"] - 2 * v["t"]
        return math.pi / 64.0 * (d**4 - di**4)

    def fibre(self, v):
        return v["d"] / 2.0

    def shear_stress_factor(self, v):
        """``k_tau`` at the neutral axis, ``m = (d - 2 t) / d`` (:func:`tube_shear_stress_factor`)."""
        return tube_shear_stress_factor((v["d"] - 2 * v["t"]) / v["d"])

    def _cowper(self, v):
        return tube_shear_factor(self.material.nu, (v["d"] - 2 * v["t"]) / v["d"])


@dataclass(frozen=True)
class SolidCircle(_Section):
    """Solid circle of diameter ``d`` (m or a design name)."""

    material: Material = ALUMINIUM
    d: float | str | None = None
    shear_factor: float | str | None = None

    PARAMETERS = (("d", "diameter"),)

    def area(self, v):
        return math.pi / 4.0 * v["d"] ** 2

    def inertia(self, v):
        return math.pi / 64.0 * v["d"] ** 4

    def fibre(self, v):
        return v["d"] / 2.0

    def shear_stress_factor(self, v):
        """``k_tau = 4/3``: ``Q(0) = d^3 / 12``, ``b(0) = d``."""
        return 4.0 / 3.0

    def _cowper(self, v):
        nu = self.material.nu
        return 6 * (1 + nu) / (7 + 6 * nu)


@dataclass(frozen=True)
class SolidRectangle(_Section):
    """Solid rectangle: width ``b`` normal to the plane of motion, height ``h`` in it (m or design names).

    Bending is in the plane of motion, about the axis along ``b``: ``I = b h^3 / 12``.
    """

    material: Material = ALUMINIUM
    b: float | str | None = None
    h: float | str | None = None
    shear_factor: float | str | None = None

    PARAMETERS = (("b", "width"), ("h", "height"))

    def area(self, v):
        return v["b"] * v["h"]

    def inertia(self, v):
        return v["b"] * v["h"] ** 3 / 12.0

    def fibre(self, v):
        return v["h"] / 2.0

    def shear_stress_factor(self, v):
        """``k_tau = 3/2``: ``Q(0) = b h^2 / 8``, ``b(0) = b``."""
        return 1.5

    def _cowper(self, v):
        nu = self.material.nu
        return 10 * (1 + nu) / (12 + 11 * nu)


@dataclass(frozen=True)
class HollowRectangle(_Section):
    """Rectangular box: width ``b`` (normal to the plane), height ``h`` (in the plane), wall ``t``.

    ``0 < t < min(b, h)/2``; bending about the axis along ``b``. No Cowper factor
    (give ``shear_factor`` as a number, or None).
    """

    material: Material = ALUMINIUM
    b: float | str | None = None
    h: float | str | None = None
    t: float | str | None = None
    shear_factor: float | None = None

    PARAMETERS = (("b", "width"), ("h", "height"), ("t", "wall thickness"))
    THIN = ("t",)
    COWPER = False

    def _violations(self, v):
        lim = min(_num(v["b"]), _num(v["h"])) / 2
        if not v["t"] < lim:
            return [f"wall thickness t = {_num(v['t']):g} m must be < min(b, h)/2 = {lim:g} m "
                    f"(b = {_num(v['b']):g} m, h = {_num(v['h']):g} m)"]
        return []

    def area(self, v):
        b, h, t = v["b"], v["h"], v["t"]
        return b * h - (b - 2 * t) * (h - 2 * t)

    def inertia(self, v):
        b, h, t = v["b"], v["h"], v["t"]
        return (b * h**3 - (b - 2 * t) * (h - 2 * t) ** 3) / 12.0

    def fibre(self, v):
        return v["h"] / 2.0

    def shear_stress_factor(self, v):
        """``k_tau = Q(0) A / (I 2 t)``, ``Q(0) = (b h^2 - b_i h_i^2) / 8``: the cut at the neutral axis
        crosses the two webs."""
        b, h, t = v["b"], v["h"], v["t"]
        Q = (b * h**2 - (b - 2 * t) * (h - 2 * t) ** 2) / 8.0
        return Q * self.area(v) / (self.inertia(v) * 2 * t)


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
        _positive(self, v, where)
        out = self._numeric(v)
        for k, val in out.items():
            ok = val >= 0 if k == "rhoI" else val > 0
            if not (math.isfinite(val) and ok):
                raise InputError(f"{where}: {k} must be {'>=' if k == 'rhoI' else '>'} 0, got {val:g} "
                                 f"at {_fmt(v)}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        _positive(self, lo, f"{where} ({self.name})", "lower bound of ")
        errors = []
        for corner in (lo, hi):
            try:
                self.check_values(corner, where)
            except InputError as exc:
                errors.append(str(exc))
        if len(errors) == 2:
            raise InputError(f"{errors[0]} (and at the upper bounds: {errors[1]})")
        if errors:
            log.warning("%s; the optimizer does not enforce it", errors[0])
