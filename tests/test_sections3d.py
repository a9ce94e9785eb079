"""Sections of the spatial beam (casmbs.fem.sections3d): closed forms, the planar sections they extend,
torsion constants against Timoshenko & Goodier's table and a finite-difference Prandtl solution, and
bad input."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from casmbs.errors import InputError
from casmbs.fem import sections, sections3d
from casmbs.fem.beam3d import PROP_NAMES
from casmbs.fem.sections import Material

ALU = Material(E=72e9, nu=0.3, rho=2700.0)


@pytest.mark.parametrize("pair", ["tube", "circle", "rectangle", "box"])
def test_in_plane_properties_are_the_planar_sections(pair):
    """EIz, c_shear_y, rhoJz, rhoA, EA are casmbs.fem.sections' EI, c_shear, rhoI, rhoA, EA (h along y is
    the planar sections' height in the plane of motion)."""
    k = 0.7
    s3, s2, v = {
        "tube": (sections3d.Tube(ALU, shear_factor="cowper"), sections.HollowTube(ALU, shear_factor="cowper"),
                 dict(d=0.05, t=0.004)),
        "circle": (sections3d.Circle(ALU, shear_factor="cowper"), sections.SolidCircle(ALU, shear_factor="cowper"),
                   dict(d=0.03)),
        "rectangle": (sections3d.Rectangle(ALU, shear_factor="cowper"),
                      sections.SolidRectangle(ALU, shear_factor="cowper"), dict(b=0.02, h=0.05)),
        "box": (sections3d.Box(ALU, shear_factor=k), sections.HollowRectangle(ALU, shear_factor=k),
                dict(b=0.04, h=0.06, t=0.003)),
    }[pair]
    a, b = s3.evaluate(v), s2.evaluate(v)
    for k3, k2 in (("EA", "EA"), ("EIz", "EI"), ("c_shear_y", "c_shear"), ("rhoA", "rhoA"), ("rhoJz", "rhoI"),
                   ("I", "I"), ("c", "c"), ("A", "A")):
        assert a[k3] == pytest.approx(b[k2], rel=1e-14), k3


def test_circular_sections_closed_forms():
    """Tube: J = 2 I = pi/32 (d^4 - d_i^4), thin-wall limit J -> 2 pi r^3 t; circle: J = pi d^4 / 32."""
    tube = sections3d.Tube(ALU).evaluate(dict(d=0.05, t=0.005))
    assert tube["J"] == pytest.approx(math.pi / 32 * (0.05**4 - 0.04**4), rel=1e-14)
    assert tube["Iy"] == tube["Iz"] == pytest.approx(tube["J"] / 2, rel=1e-14)
    assert tube["GJ"] == pytest.approx(ALU.G * tube["J"], rel=1e-14)
    assert tube["rhoJx"] == pytest.approx(ALU.rho * tube["J"], rel=1e-14)
    thin = sections3d.Tube(ALU).evaluate(dict(d=1.0, t=1e-4))
    r = (1.0 - 1e-4) / 2                                    # mean radius
    assert thin["J"] == pytest.approx(2 * math.pi * r**3 * 1e-4, rel=1e-7)
    assert sections3d.Circle(ALU).evaluate(dict(d=0.02))["J"] == pytest.approx(math.pi / 32 * 0.02**4, rel=1e-14)


#: Timoshenko & Goodier (1970), sec. 109, table: a/c, k1 (J = k1 a c^3), k2 (tau_max = T / (k2 a c^2))
TG_TABLE = [(1.0, 0.141, 0.208), (1.5, 0.196, 0.231), (2.0, 0.229, 0.246), (3.0, 0.263, 0.267),
            (5.0, 0.291, 0.291), (10.0, 0.312, 0.312)]


@pytest.mark.parametrize("ratio, k1, k2", TG_TABLE)
def test_rectangle_torsion_matches_the_published_table(ratio, k1, k2):
    """J and the peak torsion shear (mid long side) of the series, against the 3-digit table, either way
    round (the table's last digit: 0.5e-3 absolute, so 1e-3)."""
    for b, h in ((ratio, 1.0), (1.0, ratio)):
        sec = sections3d.Rectangle(ALU)
        v = dict(b=b, h=h)
        J = sec.evaluate(v)["J"]
        assert J / ratio == pytest.approx(k1, abs=1e-3)
        tau_max = max(kT for _, _, kT in sec.stress_points(v))
        assert 1.0 / (tau_max * ratio) == pytest.approx(k2, abs=1e-3)


def prandtl_fd(a, c, n):
    """Finite-difference Prandtl stress function on an a x c rectangle (grid n along c), G theta' = 1:
    (J, tau at the middle of a side of length a, tau at the middle of a side of length c)."""
    nx, ny = int(round(n * a / c)), n
    hx, hy = a / nx, c / ny
    Dx = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], (nx - 1, nx - 1)) / hx**2
    Dy = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], (ny - 1, ny - 1)) / hy**2
    lap = sp.kron(sp.eye(ny - 1), Dx) + sp.kron(Dy, sp.eye(nx - 1))
    phi = np.zeros((ny + 1, nx + 1))
    phi[1:-1, 1:-1] = spl.spsolve(lap.tocsc(), -2.0 * np.ones((nx - 1) * (ny - 1))).reshape(ny - 1, nx - 1)
    J = 2 * phi.sum() * hx * hy
    i, j = ny // 2, nx // 2
    tau_a = (-3 * phi[0, j] + 4 * phi[1, j] - phi[2, j]) / (2 * hy)
    tau_c = (-3 * phi[i, 0] + 4 * phi[i, 1] - phi[i, 2]) / (2 * hx)
    return J, tau_a, tau_c


def test_rectangle_torsion_matches_a_finite_difference_prandtl_solution():
    """2:1 rectangle: J and the shear at both mid-sides (tau = k_T T, k_T = tau / (G theta' J)) against a
    second-order FD solution extrapolated from grids 20 and 40 (Richardson)."""
    a, c = 2.0, 1.0
    coarse, fine = np.array(prandtl_fd(a, c, 20)), np.array(prandtl_fd(a, c, 40))
    J_fd, tau_long, tau_short = (4 * fine - coarse) / 3
    sec = sections3d.Rectangle(ALU)
    v = dict(b=c, h=a)                                  # long sides along y: their middles at z = +-b/2
    J = sec.evaluate(v)["J"]
    pts = {(y, z): kT for y, z, kT in sec.stress_points(v)}
    # measured 4.4e-6, 3.1e-7, 2.6e-6 relative (the extrapolated FD's own error); 1e-4 leaves margin
    assert J == pytest.approx(J_fd, rel=1e-4)
    assert pts[(0.0, c / 2)] * J == pytest.approx(tau_long, rel=1e-4)
    assert pts[(a / 2, 0.0)] * J == pytest.approx(tau_short, rel=1e-4)
    assert all(kT == 0.0 for (y, z), kT in pts.items() if y != 0 and z != 0)     # corners


def test_box_thin_wall_torsion_and_cowper():
    """Box: Bredt's J = 4 A_m^2 t / perimeter and tau = T / (2 A_m t); Cowper's box factor reduces to his
    thin-walled square 20 (1 + nu) / (48 + 39 nu); A and I equal the planar hollow rectangle's."""
    b, h, t = 0.04, 0.06, 0.002
    box = sections3d.Box(ALU, shear_factor="cowper")
    v = dict(b=b, h=h, t=t)
    out = box.evaluate(v)
    Am = (b - t) * (h - t)
    assert out["J"] == pytest.approx(4 * Am**2 * t / (2 * (b - t) + 2 * (h - t)), rel=1e-14)
    assert all(kT == pytest.approx(1 / (2 * Am * t), rel=1e-14) for _, _, kT in box.stress_points(v))
    nu = ALU.nu
    assert sections3d.cowper_box(nu, 1.0, 1.0) == pytest.approx(20 * (1 + nu) / (48 + 39 * nu), rel=1e-14)
    kappa_y = sections3d.cowper_box(nu, h - t, b - t)
    assert out["c_shear_y"] == pytest.approx(1 / (kappa_y * ALU.G * out["A"]), rel=1e-14)
    assert out["Iy"] == pytest.approx((h * b**3 - (h - 2 * t) * (b - 2 * t) ** 3) / 12, rel=1e-14)


def test_properties_accept_design_variables():
    """Every property is a differentiable CasADi expression of symbolic dimensions, also the rectangle's
    J across b = h (the series is one analytic function; fmax/fmin only order the sides)."""
    b, h = ca.SX.sym("b"), ca.SX.sym("h")
    J = sections3d.Rectangle(ALU).evaluate(dict(b=b, h=h))["J"]
    dJ = ca.Function("dJ", [b, h], [ca.gradient(J, b)])
    left, right = float(dJ(0.05 - 1e-7, 0.05)), float(dJ(0.05 + 1e-7, 0.05))
    assert left == pytest.approx(right, rel=1e-5)
    for sec, v in ((sections3d.Tube(ALU, shear_factor="cowper"), dict(d=ca.SX.sym("d"), t=ca.SX.sym("t"))),
                   (sections3d.Box(ALU, shear_factor="cowper"), dict(b=b, h=h, t=ca.SX.sym("t")))):
        out = sec.evaluate(v)
        assert all(isinstance(out[k], ca.SX) for k in ("EA", "GJ", "EIy", "EIz", "c_shear_y", "rhoJx"))
    assert sections3d.SECTION_PROPS == PROP_NAMES[:-1]


def test_user_section():
    """A user section's properties, stress points and its checks (a negative EA names itself)."""
    def fn(p):
        return dict(EA=1e6 * p["s"], GJ=2e2, EIy=3e2, EIz=4e2, GAy=5e5, GAz=None, rhoA=1.0, rhoJx=1e-3,
                    rhoJy=5e-4, rhoJz=5e-4)
    sec = sections3d.UserSection3D(fn, params=dict(s=1.0), E=1e9, stress_point_list=((0.01, 0.0, 100.0),))
    sec.validate("beam u")
    out = sec.evaluate(dict(s=2.0))
    assert out["EA"] == 2e6 and out["c_shear_y"] == 1 / 5e5 and out["c_shear_z"] == 0.0
    assert out["A"] == pytest.approx(2e-3)
    assert sec.stress_points({}) == [(0.01, 0.0, 100.0)]
    bad = sections3d.UserSection3D(fn, params=dict(s=-1.0))
    with pytest.raises(InputError, match=r"beam u \(UserSection3D\): parameter 's' must be > 0 m, got -1.0"):
        bad.validate("beam u")
    neg = sections3d.UserSection3D(lambda p: dict(fn(p), EA=-p["s"]), params=dict(s=1.0))
    with pytest.raises(InputError, match="EA must be > 0, got -1"):
        neg.validate("beam u")
    with pytest.raises(InputError, match="returns no GAz"):
        sections3d.UserSection3D(lambda p: {k: v for k, v in fn(p).items() if k != "GAz"},
                                 params=dict(s=1.0)).validate("beam u")
    with pytest.raises(InputError, match="stress point 0 must be"):
        sections3d.UserSection3D(fn, params=dict(s=1.0), stress_point_list=((0.0, 1.0),)).validate("beam u")
    # the bounds of its design variables: a lower bound <= 0 is refused by name (as the planar user section),
    # not only logged when the upper corner is valid
    with pytest.raises(InputError, match=r"beam u \(UserSection3D\): lower bound of parameter 's' must be > 0 m"):
        sec.check_bounds(dict(s=0.0), dict(s=2.0), "beam u")
    sec.check_bounds(dict(s=0.5), dict(s=2.0), "beam u")


@pytest.mark.parametrize("section, message", [
    (sections3d.Tube(ALU, d=-0.05, t=0.004), r"beam 3 \(Tube\): outer diameter d must be > 0 m, got -0.05"),
    (sections3d.Tube(ALU, d=0.05, t=0.03), r"beam 3 \(Tube\): wall thickness t = 0.03 m must be < d/2 = 0.025 m"),
    (sections3d.Rectangle(ALU, b=0.0, h=0.1), r"beam 3 \(Rectangle\): width along z b must be > 0 m, got 0.0"),
    (sections3d.Box(ALU, b=0.04, h=0.06, t=0.02), r"beam 3 \(Box\): wall thickness t = 0.02 m must be < min"),
    (sections3d.Circle(ALU, d=0.02, shear_factor=-1), r"beam 3 \(Circle\): shear_factor must be > 0, 'cowper'"),
    (sections3d.Circle(Material(E=-1.0, nu=0.3, rho=1.0), d=0.02), r"beam 3.material: Young modulus"),
    (sections3d.Circle(ALU, d=[0.02]), r"beam 3 \(Circle\): diameter d must be a number"),
])
def test_bad_sections_name_themselves(section, message):
    with pytest.raises(InputError, match=message):
        section.validate("beam 3")


def test_bounds_are_checked_like_the_planar_sections():
    box = sections3d.Box(ALU, b="b", h="h", t="t")
    box.validate("beam 1")
    with pytest.raises(InputError, match="lower bound of wall thickness t must be > 0 m, got 0.0"):
        box.check_bounds(dict(b=0.01, h=0.01, t=0.0), dict(b=0.1, h=0.1, t=0.01), "beam 1")
    with pytest.raises(InputError, match="the bounds admit no valid section"):
        box.check_bounds(dict(b=0.01, h=0.01, t=0.006), dict(b=0.01, h=0.01, t=0.008), "beam 1")


def test_point_stresses():
    """sigma = N/A + My z/Iy - Mz y/Iz at the stress points, tau = k_T T, von Mises sqrt(sigma^2 + 3 tau^2):
    the tube's extreme fibre under My and the torsion shear T r / J."""
    tube = sections3d.Tube(ALU)
    v = dict(d=0.05, t=0.005)
    out = tube.evaluate(v)
    pts = tube.stress_points(v)
    N, T, My, Mz = 1e3, 50.0, 200.0, -80.0
    sigma, tau, vm = sections3d.point_stresses([N, 0.0, 0.0, T, My, Mz], out, pts)
    r = 0.025
    top = [k for k, (y, z, _) in enumerate(pts) if abs(y) < 1e-15 and z > 0][0]     # (0, r)
    assert sigma[top] == pytest.approx(N / out["A"] + My * r / out["Iy"], rel=1e-14)
    side = [k for k, (y, z, _) in enumerate(pts) if abs(z) < 1e-15 and y > 0][0]    # (r, 0)
    assert sigma[side] == pytest.approx(N / out["A"] - Mz * r / out["Iz"], rel=1e-14)
    assert tau[top] == pytest.approx(T * r / out["J"], rel=1e-14)
    assert vm[top] == pytest.approx(math.sqrt(sigma[top] ** 2 + 3 * tau[top] ** 2), rel=1e-14)
