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
* :class:`UserSection3D`: ``function(params) -> {EA, GJ, EIy, EIz, GAy, GAz, rhoA, rhoJx, rhoJy,
  rhoJz}`` (GAy/GAz = kappa G A along y/z, None: Euler-Bernoulli), optional ``E`` (for A, Iy, Iz in
  the stresses) and ``stress_point_list`` [(y, z, k_T)].

``shear_factor``: None (Euler-Bernoulli), a number kappa (both directions), or ``"cowper"``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca

from ..errors import InputError
from .beam3d import PROP_NAMES
from .sections import ALUMINIUM, Material, tube_shear_factor

log = logging.getLogger(__name__)

#: terms (odd n = 1, 3, ..., 2 N_SERIES - 1) of the rectangle's torsion series
N_SERIES = 40
#: the section properties that make an element's ``props`` (all of :data:`beam3d.PROP_NAMES` but L0)
SECTION_PROPS = PROP_NAMES[:-1]


def _num(x):
    return float(x) if isinstance(x, (int, float)) or hasattr(x, "__float__") else x


def _is_param(x) -> bool:
    return isinstance(x, str) or (isinstance(x, (int, float)) and not isinstance(x, bool))


def _fmt(v: dict) -> str:
    return ", ".join(f"{k} = {_num(x):g} m" for k, x in v.items())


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


class _Section3D:
    """Shared behaviour of the material sections (dataclasses with a ``material``, ``shear_factor`` and
    one field per entry of ``PARAMETERS``)."""

    PARAMETERS: tuple = ()
    THIN: tuple = ()

    @property
    def kind(self) -> str:
        return type(self).__name__

    def bindings(self) -> dict:
        """{parameter: number (m) or design-variable name} for the parameters this section fixes."""
        return {p: getattr(self, p) for p, _ in self.PARAMETERS if getattr(self, p) is not None}

    def validate(self, name: str = "section") -> None:
        self.material.validate(name + ".material")
        k = self.shear_factor
        if k is not None and k != "cowper" and not (isinstance(k, (int, float)) and not isinstance(k, bool) and k > 0):
            raise InputError(f"{name} ({self.kind}): shear_factor must be > 0, 'cowper' or None, got {k!r}")
        for p, desc in self.PARAMETERS:
            val = getattr(self, p)
            if val is not None and not _is_param(val):
                raise InputError(f"{name} ({self.kind}): {desc} {p} must be a number (m) or the name of a "
                                 f"design variable, got {val!r}")
        values = self.bindings()
        if len(values) == len(self.PARAMETERS) and all(not isinstance(x, str) for x in values.values()):
            self.check_values(values, name)

    def _positive(self, v: dict, where: str, what: str = "") -> None:
        for p, desc in self.PARAMETERS:
            val = v[p]
            if not (math.isfinite(val) and val > 0):
                raise InputError(f"{where} ({self.kind}): {what}{desc} {p} must be > 0 m, got {_num(val)!r}")

    def check_values(self, v: dict, where: str) -> None:
        """Numeric values (m) of every parameter: each > 0 and the section's own conditions."""
        self._positive(v, where)
        for text in self._violations(v):
            raise InputError(f"{where} ({self.kind}): {text}")

    def check_bounds(self, lo: dict, hi: dict, where: str) -> None:
        """Every lower bound > 0 and at least one valid section in the box (as in casmbs.fem.sections)."""
        self._positive(lo, where, "lower bound of ")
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
        r = v["d"] / 2
        kT = r / self.torsion_constant(v)
        return [(r * math.cos(2 * math.pi * k / self.n_points), r * math.sin(2 * math.pi * k / self.n_points), kT)
                for k in range(self.n_points)]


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
        r = v["d"] / 2
        kT = r / self.torsion_constant(v)
        return [(r * math.cos(2 * math.pi * k / self.n_points), r * math.sin(2 * math.pi * k / self.n_points), kT)
                for k in range(self.n_points)]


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
