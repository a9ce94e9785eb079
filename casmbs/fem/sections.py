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

* :class:`UserSection` (:mod:`casmbs.fem.sections_user`, re-exported here):
  ``function(params) -> (EA, EI, GA_s, rhoA, rhoI, c)`` of CasADi symbols, ``GA_s = kappa G A``
  (None: Euler-Bernoulli).

For the material sections ``EA = E A``, ``EI = E I``, ``rhoA = rho A``, ``rhoI = rho I``.
Shear factor ``kappa`` (``shear_factor``): None (Euler-Bernoulli), a number, or
``"cowper"`` (Cowper, J. Appl. Mech. 33, 1966): solid circle
``6 (1 + nu) / (7 + 6 nu)``, solid rectangle ``10 (1 + nu) / (12 + 11 nu)``, hollow
tube :func:`tube_shear_factor` with ``m = d_i / d``.

Each parameter of a section (``d``, ``t``, ``b``, ``h``, or a user section's names)
is either a fixed number (m) or the name of a design variable of the model
(a string); :meth:`check_values` checks a set of numeric values and names the
offending one, :meth:`check_bounds` checks that design-variable bounds admit a
valid section (the checks shared with the spatial sections: :mod:`casmbs.fem.section_checks`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputError
from .section_checks import ParametricSection, check_parameter_types, positive
from .section_checks import num as _num
from .sections_user import USER_OUTPUTS, UserSection  # noqa: F401 - re-exported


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

    # -- the common section interface (see ParametricSection) ---------------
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
        positive(self, v, where)

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        positive(self, lo, where, "lower bound of ")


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


class _Section(ParametricSection):
    """Shared behaviour of the planar material sections below: their parameters, bindings and checks
    (:class:`~casmbs.fem.section_checks.ParametricSection`) and the shear factor (``COWPER``: whether
    ``shear_factor="cowper"`` is available)."""

    COWPER = True

    def validate(self, name: str = "section") -> None:
        self.material.validate(name + ".material")
        k = self.shear_factor
        if k is not None and not (k == "cowper" and self.COWPER) and not (
                isinstance(k, (int, float)) and not isinstance(k, bool) and k > 0):
            allowed = "> 0, 'cowper' or None" if self.COWPER else "> 0 or None (no Cowper factor for this section)"
            raise InputError(f"{name} ({self.kind}): shear_factor must be {allowed}, got {k!r}")
        check_parameter_types(self, name)

    def _positive(self, v: dict, where: str, what: str = "") -> None:
        positive(self, v, f"{where} ({self.kind})", what)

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
