"""The design filter along a member's arc (casmbs.design.filters) and its wiring (DesignProblem.filters).

The matrix is checked against its closed form (hat weights, normalized), its convex-combination
properties and the continuum limit: on a fine mesh ``W x`` of ``x(s) = s^2`` tends, inside the
member, to the hat-weighted mean ``s^2 + r^2 / 6`` (exact integral). The wiring is checked on the
robot: the filtered problem's sections, mass and stresses at ``d`` equal the unfiltered problem's at
``W d``, and its exact adjoint gradient equals central differences (the chain rule through ``W``).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.aggregation import Aggregation
from casmbs.design.filters import ArcFilter, resample_uniform, uniform_arc_filter
from casmbs.design.problem import MemberFilter
from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble

#: J v against the central difference along v (step 1e-4 of v): measured 3e-10 and 6e-9 relative
REL_FD = 1e-7


def test_interior_row_is_the_normalized_hat():
    h, n = 0.1, 11
    W = uniform_arc_filter("m", n, n * h, 2.5 * h).matrix().toarray()
    hat = np.array([0.5, 1.5, 2.5, 1.5, 0.5]) / 6.5        # (r - |s_i - s_j|) / sum, r = 2.5 h
    np.testing.assert_allclose(W[5, 3:8], hat, rtol=1e-14)
    assert np.count_nonzero(W[5]) == 5
    np.testing.assert_allclose(W.sum(axis=1), 1.0, rtol=1e-14)
    assert W.min() >= 0.0
    # at the root only the elements inside the member weigh: the row is the hat's right half, renormalized
    np.testing.assert_allclose(W[0, :3], np.array([2.5, 1.5, 0.5]) / 4.5, rtol=1e-14)


@pytest.mark.parametrize("radius", [0.0, 0.05, 0.1])
def test_radius_up_to_the_spacing_is_the_identity(radius):
    W = uniform_arc_filter("m", 6, 0.6, radius).matrix()
    np.testing.assert_array_equal(W.toarray(), np.eye(6))


def test_unequal_elements_weigh_by_length():
    f = ArcFilter("m", (0.05, 0.2, 0.4), (0.1, 0.2, 0.2), 0.5, 0.3)
    W = f.matrix().toarray()
    w = np.array([0.3 * 0.1, 0.15 * 0.2, 0.0])              # row 0: (r - |ds|) l_j
    np.testing.assert_allclose(W[0], w / w.sum(), rtol=1e-14)


def test_fine_mesh_tends_to_the_hat_mean():
    """x(s) = s^2: int (r - |u|) (s + u)^2 du / r^2 = s^2 + r^2 / 6 for s at least r from the ends."""
    L, r = 1.0, 0.1
    errs = []
    for n in (100, 400):
        f = uniform_arc_filter("m", n, L, r)
        s = np.asarray(f.centres)
        y = f.matrix() @ s**2
        inner = (s > r) & (s < L - r)
        errs.append(np.max(np.abs(y[inner] - (s[inner] ** 2 + r**2 / 6))))
    assert errs[1] < 0.01 * r**2 / 6          # 1 % of the filter's shift at n = 400 ...
    assert errs[1] < errs[0] / 10             # ... and second order (measured 1.7e-5, 1.0e-6: 16x for 4x)


@pytest.mark.parametrize("radius, match", [(-0.01, r"radius must lie in \[0, 0.6\] m .* got -0.01"),
                                           (0.61, r"got 0.61"), (float("nan"), "got nan"), (True, "got True")])
def test_bad_radius_names_the_member(radius, match):
    with pytest.raises(InputError, match=r"filter of member 'link1': .*" + match):
        uniform_arc_filter("link1", 4, 0.6, radius)


@pytest.mark.parametrize("radius", ["-0.01", "0.7"])
def test_bad_robot_filter_radius_is_an_option_error(robot, radius):
    with pytest.raises(InputError, match=rf"option 'filter_radius': must lie in \[0, 0.6\] m .*got {radius}"):
        robot.build(filter_radius=radius)


def test_bad_filter_wiring(robot):
    pb = robot.build(**robot.SMALL, design_elements=3)
    arc = uniform_arc_filter("link1", 3, 0.6, 0.3)
    for filters, match in (((MemberFilter(("d1", "d2"), arc),), "2 design variables for 3 filter elements"),
                           ((MemberFilter(("d1", "d2", "dx"), arc),), "unknown design variable 'dx'"),
                           ((MemberFilter(("d1", "d2", "d3"), arc), MemberFilter(("d3", "d4", "d5"), arc)),
                            "'d3' is in two filters")):
        with pytest.raises(InputError, match=match):
            type(pb)(pb.name, robot.build(**robot.SMALL, design_elements=3).model, pb.h, pb.rho_inf, pb.start,
                     pb.design0, pb.lower, pb.upper, formulations=pb.formulations, filters=filters)


@pytest.fixture(scope="module")
def filtered(robot):
    kw = dict(robot.SMALL, design_elements=5, wall_design=True, allowable=25e6)
    return robot.build(**kw, filter_radius=0.15), robot.build(**kw)


def test_sections_see_the_filtered_design(filtered):
    pf, p0 = filtered
    W = pf.model.design_map
    assert W.shape == (20, 20) and W.nnz == 4 * (5 + 2 * 4)  # 4 members, radius 0.15 m > spacing 0.12 m
    d = np.random.default_rng(1).uniform(pf.lower, pf.upper)
    dp = pf.physical_design(d)
    assert not np.allclose(dp, d)
    assert np.all((dp >= pf.lower) & (dp <= pf.upper))
    sf, s0 = assemble(pf.model), assemble(p0.model)
    assert float(sf.structural_mass(d)) == pytest.approx(float(s0.structural_mass(dp)), rel=1e-14)
    np.testing.assert_allclose(np.asarray(sf.element_props(d)), np.asarray(s0.element_props(dp)), rtol=1e-14)
    q = sf.q_ref
    assert float(pf.measure_function("stress")(q, 0.0, d)[3]) == pytest.approx(
        float(p0.measure_function("stress")(q, 0.0, dp)[3]), rel=1e-14)


def test_adjoint_gradient_through_the_filter(filtered):
    """Two directional derivatives J v of a KS aggregate of Eq. (22) and every section's stress against the
    five-point central difference along v (v spreads over all 20 variables, so every block of W counts)."""
    pf, _ = filtered
    ev = ConstraintSensitivities(pf, "eq22_stress", aggregation=Aggregation("ks", 20.0))
    d = pf.design0 * np.linspace(0.9, 1.1, pf.design0.size)
    J = ev.jacobian(d, "discrete_adjoint")
    for seed in (2, 3):
        v = np.random.default_rng(seed).uniform(-1.0, 1.0, d.size) * d
        fd = central_differences(lambda a: ev.values(d + (a[0] - 1.0) * v), np.array([1.0]), 1e-4)
        assert float((J @ v)[0]) == pytest.approx(float(fd[0, 0]), rel=REL_FD)


def test_design_plots_draw_the_filtered_sections(filtered):
    from casmbs.report.design_plots import section_profiles

    pf, p0 = filtered
    d = np.random.default_rng(4).uniform(pf.lower, pf.upper)
    got, want = section_profiles(pf, d), section_profiles(p0, pf.physical_design(d))
    for body in want:
        for key in want[body]:
            np.testing.assert_allclose(got[body][key], want[body][key], rtol=1e-14)


def test_resample_carries_a_coarse_design_to_a_finer_mesh():
    """Linear in arc length between the coarse centres (a linear field is kept there, to round-off), the
    end values held outside them, inside the coarse values' range; the same mesh is the identity."""
    coarse = 0.02 + 0.04 * (np.arange(5) + 0.5) / 5           # d(s) = 0.02 + 0.04 s on the member [0, 1]
    fine = resample_uniform(coarse, 50)
    s = (np.arange(50) + 0.5) / 50
    inside = (s >= 0.1) & (s <= 0.9)
    np.testing.assert_allclose(fine[inside], 0.02 + 0.04 * s[inside], rtol=1e-14)
    assert np.all(fine[s < 0.1] == coarse[0]) and np.all(fine[s > 0.9] == coarse[-1])
    rough = np.array([0.05, 0.02, 0.06, 0.02])
    assert np.all((resample_uniform(rough, 37) >= 0.02) & (resample_uniform(rough, 37) <= 0.06))
    np.testing.assert_array_equal(resample_uniform(rough, 4), rough)


@pytest.mark.parametrize("values,n,match", [([], 5, "non-empty"), ([1.0, np.nan], 5, "finite"),
                                            ([1.0], 0, "integer >= 1"), ([1.0], 2.5, "integer >= 1")])
def test_resample_bad_input_names_itself(values, n, match):
    with pytest.raises(InputError, match=match):
        resample_uniform(values, n)
