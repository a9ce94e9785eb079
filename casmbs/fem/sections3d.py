r"""Cross-sections of the spatial beam (:mod:`casmbs.fem.beam3d`), as functions of their parameters.

The API follows :mod:`casmbs.fem.sections`: every parameter (a dimension in m) is a fixed number or
the name of a design variable, properties are written in plain arithmetic so that floats, numpy and
CasADi symbols all pass, and bad values raise :class:`~casmbs.errors.InputError` naming the section
and the value, before any build.

Axes: the section lies in the element's (y, z) plane (``y`` the section axis given to the element,
``z = x cross y``). For the planar twin of a 2-D model, y lies in the plane of motion: a section's
dimension along y (``h`` below) is the 2-D sections' "height in the plane of motion" and its
dimension along z (``b``) their "width normal to the plane", so that ``EIz`` here is their ``EI``.

Every section gives, per unit length (SI; :meth:`_Section3D.evaluate`)::

    EA, GJ                  axial and St-Venant torsional stiffness        [N], [N m^2]
    EIy, EIz                bending stiffness about y and about z          [N m^2]
    c_shear_y, c_shear_z    shear compliance 1/(kappa G A) along y, z (0: Euler-Bernoulli)  [1/N]
    rhoA                    mass per length                                [kg/m]
    rhoJx, rhoJy, rhoJz     rotary inertia per length, rho (Iy + Iz), rho Iy, rho Iz        [kg m]
    A, Iy, Iz, J            area and second moments, torsion constant      [m^2], [m^4]
    I, c                    Iz and the extreme fibre distance along y: the planar sections' keys
                            for bending in the x-y plane                   [m^4], [m]

and stress points (:meth:`stress_points`): section points ``(y, z)`` with a torsion shear factor
``k_T`` (1/m^3, ``tau = k_T T``), where :func:`point_stresses` evaluates::

    sigma = N/A + My z / Iy - Mz y / Iz,     tau = k_T T,     sigma_vM = sqrt(sigma^2 + 3 tau^2)

(transverse shear is left out of the von Mises stress: it peaks at the neutral axis, where the
bending stress vanishes).

Sections (``y`` dimension ``h``, ``z`` dimension ``b``):

* :class:`Tube` (``d``, ``t``, ``0 < t < d/2``): ``d_i = d - 2 t``, ``A = pi/4 (d^2 - d_i^2)``,
  ``Iy = Iz = pi/64 (d^4 - d_i^4)``, ``J = Iy + Iz`` (exact for a circular tube), ``k_T = (d/2)/J``;
  Cowper's ``kappa`` of the hollow circle (:func:`casmbs.fem.sections.tube_shear_factor`).
* :class:`Circle` (``d``): ``A = pi d^2/4``, ``Iy = Iz = pi d^4/64``, ``J = pi d^4/32``; Cowper
  ``kappa = 6 (1 + nu)/(7 + 6 nu)``.
* :class:`Rectangle` (``b``, ``h``): ``A = b h``, ``Iz = b h^3/12``, ``Iy = h b^3/12``; with
  ``a = max(b, h)``, ``c = min(b, h)``, the St-Venant series (Timoshenko & Goodier, *Theory of
  Elasticity*, 3rd ed., 1970, sec. 109)::

      J = a c^3 / 3 [1 - 192 c / (pi^5 a) sum_{n odd} tanh(n pi a / (2 c)) / n^5]
      tau(middle of a side of length s; s' the other side)
          = T s' / J [1 - 8/pi^2 sum_{n odd} 1 / (n^2 cosh(n pi s / (2 s')))]

  (the maximum at the middle of the long sides; 1/n^5 and 1/cosh converge fast, :data:`N_SERIES`
  terms); Cowper ``kappa = 10 (1 + nu)/(12 + 11 nu)``. Stress points: the 4 corners (``tau = 0``) and
  the 4 mid-sides.
* :class:`Box` (``b``, ``h``, wall ``t < min(b, h)/2``): exact ``A``, ``Iy``, ``Iz`` of the hollow
  rectangle; thin-wall torsion (Bredt) on the wall's centre line ``b_m = b - t``, ``h_m = h - t``::

      A_m = b_m h_m,   J = 4 A_m^2 t / (2 (b_m + h_m)),   tau = T / (2 A_m t)

  and Cowper's thin-walled box (his Table 1, ``m = n = b_m/h_m`` for shear along y, the web depth
  ``h_m``; ``h_m/b_m`` along z)::

      kappa = 10 (1 + nu)(1 + 3 m)^2 / [(12 + 72 m + 150 m^2 + 90 m^3) + nu (11 + 66 m + 135 m^2 + 90 m^3)
              + 10 n^2 ((3 + nu) m + 3 m^2)]      (square: 20 (1 + nu) / (48 + 39 nu))

  Stress points: the 4 outer corners and the 4 outer mid-sides, each with the Bredt ``k_T``.
* :class:`UserSection3D` (:mod:`casmbs.fem.sections3d_user`, re-exported here): ``function(params) -> {EA, GJ, EIy, EIz, GAy, GAz, rhoA, rhoJx, rhoJy,
  rhoJz}`` (GAy/GAz = kappa G A along y/z, None: Euler-Bernoulli), optional ``E`` (for A, Iy, Iz in
  the stresses) and ``stress_point_list`` [(y, z, k_T)].

``shear_factor``: None (Euler-Bernoulli), a number kappa (both directions), or ``"cowper"``.

The parameter checks (numbers or design-variable names, each > 0, the bounds' corners) are the planar
sections' (:mod:`casmbs.fem.section_checks`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from ..errors import InputError
from .beam3d import PROP_NAMES
from .section_checks import ParametricSection, check_parameter_types
from .section_checks import num as _num
from .sections import ALUMINIUM, Material, tube_shear_factor
from .sections3d_user import USER_OUTPUTS, UserSection3D  # noqa: F401 - re-exported


#: terms (odd n = 1, 3, ..., 2 N_SERIES - 1) of the rectangle's torsion series
N_SERIES = 40
#: the section properties that make an element's ``props`` (all of :data:`beam3d.PROP_NAMES` but L0)
SECTION_PROPS = PROP_NAMES[:-1]


def _fmax(a, b):
    return max(a, b) if isinstance(a, (int, float)) and isinstance(b, (int, float)) else ca.fmax(a, b)


def _fmin(a, b):
    return min(a, b) if isinstance(a, (int, float)) and isinstance(b, (int, float)) else ca.fmin(a, b)


def _tanh(x):
    return math.tanh(x) if isinstance(x, (int, float)) else ca.tanh(x)


def _cosh(x):
    return math.cosh(min(x, 700.0)) if isinstance(x, (int, float)) else ca.cosh(ca.fmin(x, 700.0))


def rectangle_torsion_constant(a, c):
    """St-Venant torsion constant J [m^4] of a solid rectangle, sides ``a >= c`` [m] (series)."""
    s = sum(_tanh(n * math.pi * a / (2 * c)) / n**5 for n in range(1, 2 * N_SERIES, 2))
    return a * c**3 / 3.0 * (1 - 192.0 * c / (math.pi**5 * a) * s)


def rectangle_side_shear(s_len, s_other):
    """``tau J / T`` [m] at the middle of a rectangle's side of length ``s_len`` (other side ``s_other``)."""
    total = sum(1.0 / (n**2 * _cosh(n * math.pi * s_len / (2 * s_other))) for n in range(1, 2 * N_SERIES, 2))
    return s_other * (1 - 8.0 / math.pi**2 * total)


def cowper_box(nu, depth, width):
    """Cowper's shear factor of a thin-walled box of equal walls, shear along ``depth`` (centre-line m)."""
    m = n = width / depth
    num = 10 * (1 + nu) * (1 + 3 * m) ** 2
    den = ((12 + 72 * m + 150 * m**2 + 90 * m**3) + nu * (11 + 66 * m + 135 * m**2 + 90 * m**3)
           + 10 * n**2 * ((3 + nu) * m + 3 * m**2))
    return num / den


class _Section3D(ParametricSection):
    """Shared behaviour of the spatial material sections: their parameters, bindings and checks
    (:class:`~casmbs.fem.section_checks.ParametricSection`), the shear factor and the properties."""

    def validate(self, name: str = "section") -> None:
        self.material.validate(name + ".material")
        k = self.shear_factor
        if k is not None and k != "cowper" and not (isinstance(k, (int, float)) and not isinstance(k, bool) and k > 0):
            raise InputError(f"{name} ({self.kind}): shear_factor must be > 0, 'cowper' or None, got {k!r}")
        check_parameter_types(self, name)
        values = self.bindings()
        if len(values) == len(self.PARAMETERS) and all(not isinstance(x, str) for x in values.values()):
            self.check_values(values, name)

    def _positive(self, v: dict, where: str, what: str = "") -> None:
        for p, desc in self.PARAMETERS:
            val = v[p]
            if not (math.isfinite(val) and val > 0):
                raise InputError(f"{where} ({self.kind}): {what}{desc} {p} must be > 0 m, got {_num(val)!r}")

    def _compliance(self, A, kappa_cowper):
        k = self.shear_factor
        if k is None:
            return 0.0
        return 1.0 / ((kappa_cowper if k == "cowper" else k) * self.material.G * A)

    def evaluate(self, v: dict) -> dict:
        """The section properties (module docstring) of parameter values ``v`` (floats or CasADi)."""
        A, Iy, Iz, J = self.area(v), self.Iy(v), self.Iz(v), self.torsion_constant(v)
        m = self.material
        ky, kz = self._cowper(v)
        return dict(EA=m.E * A, GJ=m.G * J, EIy=m.E * Iy, EIz=m.E * Iz, c_shear_y=self._compliance(A, ky),
                    c_shear_z=self._compliance(A, kz), rhoA=m.rho * A, rhoJx=m.rho * (Iy + Iz),
                    rhoJy=m.rho * Iy, rhoJz=m.rho * Iz, A=A, Iy=Iy, Iz=Iz, J=J, I=Iz, c=self.fibre_y(v))


def circle_points(r, J, n: int) -> list:
    """``n`` stress points equally spaced on the outer circle of radius ``r`` of a round section of torsion
    constant ``J``: (y, z, k_T) with ``k_T = r / J`` (``tau = k_T T``)."""
    kT = r / J
    return [(r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n), kT) for k in range(n)]


@dataclass(frozen=True)
class Tube(_Section3D):
    """Hollow circle: outer diameter ``d`` and wall ``t`` (m or design names), ``0 < t < d/2``."""

    material: Material = ALUMINIUM
    d: float | str | None = None
    t: float | str | None = None
    shear_factor: float | str | None = None
    #: stress points, evenly spaced on the outer circle (the bending peak is missed by at most
    #: 1 - cos(pi / n_points) of its value: 7.6 % for 8 points)
    n_points: int = 8

    PARAMETERS = (("d", "outer diameter"), ("t", "wall thickness"))
    THIN = ("t",)

    def _violations(self, v):
        if not v["t"] < v["d"] / 2:
            return [f"wall thickness t = {_num(v['t']):g} m must be < d/2 = {_num(v['d']) / 2:g} m"]
        return []

    def area(self, v):
        d, di = v["d"], v["d"] - 2 * v["t"]
        return math.pi / 4.0 * (d**2 - di**2)

    def Iy(self, v):  # noqa: N802 - the textbook name
        d, di = v["d"], v["d"] - 2 * v["t"]
        return math.pi / 64.0 * (d**4 - di**4)

    Iz = Iy

    def fibre_y(self, v):
        return v["d"] / 2.0

    def torsion_constant(self, v):
        return 2 * self.Iy(v)

    def _cowper(self, v):
        k = tube_shear_factor(self.material.nu, (v["d"] - 2 * v["t"]) / v["d"])
        return k, k

    def stress_points(self, v) -> list:
        return circle_points(v["d"] / 2, self.torsion_constant(v), self.n_points)


@dataclass(frozen=True)
class Circle(_Section3D):
    """Solid circle of diameter ``d`` (m or a design name)."""

    material: Material = ALUMINIUM
    d: float | str | None = None
    shear_factor: float | str | None = None
    n_points: int = 8

    PARAMETERS = (("d", "diameter"),)

    def area(self, v):
        return math.pi / 4.0 * v["d"] ** 2

    def Iy(self, v):  # noqa: N802
        return math.pi / 64.0 * v["d"] ** 4

    Iz = Iy

    def fibre_y(self, v):
        return v["d"] / 2.0

    def torsion_constant(self, v):
        return math.pi / 32.0 * v["d"] ** 4

    def _cowper(self, v):
        nu = self.material.nu
        k = 6 * (1 + nu) / (7 + 6 * nu)
        return k, k

    def stress_points(self, v) -> list:
        return circle_points(v["d"] / 2, self.torsion_constant(v), self.n_points)


@dataclass(frozen=True)
class Rectangle(_Section3D):
    """Solid rectangle: ``h`` along the section's y axis, ``b`` along z (m or design names)."""

    material: Material = ALUMINIUM
    b: float | str | None = None
    h: float | str | None = None
    shear_factor: float | str | None = None

    PARAMETERS = (("b", "width along z"), ("h", "height along y"))

    def area(self, v):
        return v["b"] * v["h"]

    def Iy(self, v):  # noqa: N802
        return v["h"] * v["b"] ** 3 / 12.0

    def Iz(self, v):  # noqa: N802
        return v["b"] * v["h"] ** 3 / 12.0

    def fibre_y(self, v):
        return v["h"] / 2.0

    def torsion_constant(self, v):
        b, h = v["b"], v["h"]
        return rectangle_torsion_constant(_fmax(b, h), _fmin(b, h))

    def _cowper(self, v):
        nu = self.material.nu
        k = 10 * (1 + nu) / (12 + 11 * nu)
        return k, k

    def stress_points(self, v) -> list:
        b, h = v["b"], v["h"]
        J = self.torsion_constant(v)
        corners = [(sy * h / 2, sz * b / 2, 0.0) for sy in (1, -1) for sz in (1, -1)]
        # sides at y = +-h/2 have length b; sides at z = +-b/2 have length h
        k_y = rectangle_side_shear(b, h) / J
        k_z = rectangle_side_shear(h, b) / J
        return corners + [(h / 2, 0.0, k_y), (-h / 2, 0.0, k_y), (0.0, b / 2, k_z), (0.0, -b / 2, k_z)]


@dataclass(frozen=True)
class Box(_Section3D):
    """Rectangular box: ``h`` along y, ``b`` along z, wall ``t`` (m or design names), ``t < min(b, h)/2``."""

    material: Material = ALUMINIUM
    b: float | str | None = None
    h: float | str | None = None
    t: float | str | None = None
    shear_factor: float | str | None = None

    PARAMETERS = (("b", "width along z"), ("h", "height along y"), ("t", "wall thickness"))
    THIN = ("t",)

    def _violations(self, v):
        lim = min(_num(v["b"]), _num(v["h"])) / 2
        if not v["t"] < lim:
            return [f"wall thickness t = {_num(v['t']):g} m must be < min(b, h)/2 = {lim:g} m "
                    f"(b = {_num(v['b']):g} m, h = {_num(v['h']):g} m)"]
        return []

    def area(self, v):
        b, h, t = v["b"], v["h"], v["t"]
        return b * h - (b - 2 * t) * (h - 2 * t)

    def Iy(self, v):  # noqa: N802
        b, h, t = v["b"], v["h"], v["t"]
        return (h * b**3 - (h - 2 * t) * (b - 2 * t) ** 3) / 12.0

    def Iz(self, v):  # noqa: N802
        b, h, t = v["b"], v["h"], v["t"]
        return (b * h**3 - (b - 2 * t) * (h - 2 * t) ** 3) / 12.0

    def fibre_y(self, v):
        return v["h"] / 2.0

    def _median_area(self, v):
        return (v["b"] - v["t"]) * (v["h"] - v["t"])

    def torsion_constant(self, v):
        bm, hm, t = v["b"] - v["t"], v["h"] - v["t"], v["t"]
        return 4 * (bm * hm) ** 2 * t / (2 * (bm + hm))

    def _cowper(self, v):
        bm, hm, nu = v["b"] - v["t"], v["h"] - v["t"], self.material.nu
        return cowper_box(nu, hm, bm), cowper_box(nu, bm, hm)

    def stress_points(self, v) -> list:
        b, h = v["b"], v["h"]
        kT = 1.0 / (2 * self._median_area(v) * v["t"])
        pts = [(sy * h / 2, sz * b / 2) for sy in (1, -1) for sz in (1, -1)]
        pts += [(h / 2, 0.0), (-h / 2, 0.0), (0.0, b / 2), (0.0, -b / 2)]
        return [(y, z, kT) for y, z in pts]


def element_props(section_values: dict, L0) -> list:
    """The element's ``props`` (:data:`beam3d.PROP_NAMES` order, 11) from :meth:`evaluate`'s dict and L0 [m]."""
    return [section_values[k] for k in SECTION_PROPS] + [L0]


def point_stresses(s, values: dict, points: list):
    """(sigma, tau, sigma_vM) lists [Pa] at ``points`` [(y, z, k_T)] for section forces ``s`` =
    [N, Vy, Vz, T, My, Mz] (:data:`beam3d.SECTION_FORCE_NAMES`) and the section's ``values``."""
    N, T, My, Mz = s[0], s[3], s[4], s[5]
    A, Iy, Iz = values["A"], values["Iy"], values["Iz"]
    sigma = [N / A + My * z / Iy - Mz * y / Iz for y, z, _ in points]
    tau = [kT * T for _, _, kT in points]
    vm = [(sg**2 + 3 * tu**2) ** 0.5 for sg, tu in zip(sigma, tau)]
    return sigma, tau, vm
