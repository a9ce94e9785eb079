"""MMA and GCMMA (casmbs.optim.mma) on textbook problems, each optimum checked independently.

* Svanberg's cantilever beam (Int. J. Numer. Meth. Eng. 24, 1987, section 6.1): five square
  hollow segments, ``min 0.0624 sum x_j  s.t.  61/x1^3 + 37/x2^3 + 19/x3^3 + 7/x4^3 + 1/x5^3 <= 1``;
  published optimum f = 1.340 at x = (6.016, 5.309, 4.494, 3.502, 2.153); here also the
  closed form of its KKT conditions (x_j = (3 C_j / lam)^(1/4) ...), by SciPy's SLSQP.
* Svanberg's two-bar truss (same paper, section 6.2): ``min x1 sqrt(1 + x2^2)`` under two stress
  constraints; published optimum f = 1.51 at x = (1.41, 0.38); SLSQP as the independent check.
* Rosenbrock's function in the unit disk: optimum f = 0.045675 at (0.7864, 0.6177) (SLSQP).
* n = 10,000 variables: ``min mean(x)  s.t.  mean(a / x) <= 1,  mean(x) <= 5``, closed form
  ``x_j = sqrt(a_j) mean(sqrt(a))`` (Lagrange), in small memory (no n x n matrix).
* A filtered member (the robot's link in miniature): ``p = W x`` by the hat filter of radius 0.05 m on
  50 elements of a 0.6 m member (cond(W) = 100), ``min h sum p_i^2  s.t.  sum_i c_ki / p_i^4 <= 1``
  (three load cases, the tip-side elements at their lower bound); SLSQP as the independent check.
"""
from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
from scipy.optimize import minimize

from casmbs.design.filters import uniform_arc_filter
from casmbs.optim.mma import Approximation, check_options, kkt_residual, mma, subsolv
from casmbs.optim.mma_mapped import LinearMap, spd_solve, subsolv_mapped

#: Svanberg (1987), cantilever beam: the constraint's coefficients and the published optimum (3-4 digits)
CANTILEVER_C = np.array([61.0, 37.0, 19.0, 7.0, 1.0])
CANTILEVER_X = np.array([6.016, 5.309, 4.494, 3.502, 2.153])
CANTILEVER_F = 1.340
#: Svanberg (1987), two-bar truss, published optimum (2-3 digits)
TWO_BAR_X, TWO_BAR_F = np.array([1.41, 0.38]), 1.51
#: an optimum reached by MMA: relative difference to SLSQP's (tight tolerance) per variable and in f
SAME_RTOL = 1e-5


def _slsqp(f, gf, g, jg, x0, lo, up):
    """The independent optimum: SciPy's SLSQP to 1e-14 (constraints g <= 0)."""
    r = minimize(f, x0, jac=gf, bounds=list(zip(lo, up)), method="SLSQP", options={"ftol": 1e-14, "maxiter": 500},
                 constraints=[{"type": "ineq", "fun": lambda x: -g(x), "jac": lambda x: -jg(x)}])
    assert r.success, r.message
    return r.x


def cantilever():
    C = CANTILEVER_C
    return (lambda x: 0.0624 * x.sum(), lambda x: np.full(5, 0.0624), lambda x: np.array([np.sum(C / x**3) - 1.0]),
            lambda x: (-3 * C / x**4)[None, :], np.full(5, 5.0), np.ones(5), np.full(5, 10.0))


def two_bar():
    def g(x):
        s = np.sqrt(1 + x[1] ** 2)
        return 0.124 * s * np.array([8 / x[0] + 1 / (x[0] * x[1]), 8 / x[0] - 1 / (x[0] * x[1])]) - 1

    def jg(x):
        x1, x2 = x
        s = np.sqrt(1 + x2**2)
        a1, a2 = 8 / x1 + 1 / (x1 * x2), 8 / x1 - 1 / (x1 * x2)
        return 0.124 * np.array([[s * (-8 / x1**2 - 1 / (x1**2 * x2)), x2 / s * a1 - s / (x1 * x2**2)],
                                 [s * (-8 / x1**2 + 1 / (x1**2 * x2)), x2 / s * a2 + s / (x1 * x2**2)]])
    return (lambda x: x[0] * np.sqrt(1 + x[1] ** 2), lambda x: np.array([np.sqrt(1 + x[1] ** 2),
                                                                      x[0] * x[1] / np.sqrt(1 + x[1] ** 2)]),
            g, jg, np.array([1.5, 0.5]), np.array([0.2, 0.1]), np.array([4.0, 1.6]))


def rosenbrock_disk():
    return (lambda x: (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2,
            lambda x: np.array([-2 * (1 - x[0]) - 400 * x[0] * (x[1] - x[0] ** 2), 200 * (x[1] - x[0] ** 2)]),
            lambda x: np.array([x @ x - 1.0]), lambda x: 2 * x[None, :], np.array([-1.0, 1.0]),
            np.full(2, -1.5), np.full(2, 1.5))


@pytest.mark.parametrize("variant", ["mma", "gcmma"])
@pytest.mark.parametrize("case,published", [(cantilever, (CANTILEVER_X, CANTILEVER_F, 2e-3)),
                                            (two_bar, (TWO_BAR_X, TWO_BAR_F, 2e-2))])
def test_svanberg_problems_reach_the_published_optimum(case, published, variant):
    f, gf, g, jg, x0, lo, up = case()
    r = mma(f, gf, g, jg, x0, lo, up, 100, {"mma_variant": variant})
    assert r["status"] == "Solve_Succeeded", r
    assert r["kkt"] <= 1e-6 and r["theta"] <= 1e-6
    x_pub, f_pub, rtol = published          # the paper's digits
    assert np.allclose(r["x"], x_pub, rtol=rtol) and r["f"] == pytest.approx(f_pub, rel=rtol)
    ref = _slsqp(f, gf, g, jg, x0, lo, up)
    assert np.max(np.abs(r["x"] - ref) / ref) <= SAME_RTOL
    assert r["f"] == pytest.approx(f(ref), rel=SAME_RTOL)
    assert r["iterations"] <= 25
    assert np.all(r["lam_g"] >= 0)


def test_gcmma_keeps_every_iterate_feasible_and_mma_does_not():
    """GCMMA's conservative approximations keep the cantilever's iterates feasible from a feasible start;
    plain MMA's first step overshoots the constraint (the inner loop is what differs)."""
    f, gf, g, jg, x0, lo, up = cantilever()
    x0 = np.full(5, 6.0)                   # feasible: g = 125/216 - 1 < 0
    seen = {"mma": [], "gcmma": []}
    for variant in seen:
        r = mma(f, gf, g, jg, x0, lo, up, 100, {"mma_variant": variant}, lambda x, gv: seen[variant].append(gv[0]))
        assert r["success"]
    assert max(seen["gcmma"]) <= 1e-9
    assert max(seen["mma"]) > 1e-3
    assert r["inner_iterations"] > 0 and r["evaluations"] == r["iterations"] + 1 + r["inner_iterations"]


def test_gcmma_approaches_rosenbrock_in_the_disk():
    """From (-1, 1) across the curved valley; GCMMA's rate along the disk's edge is linear and slow, so
    120 iterations end at the iteration limit 1e-5 from the optimum (plain MMA stalls at f = 0.58:
    its asymptotes shrink while it oscillates, the reason for GCMMA)."""
    f, gf, g, jg, x0, lo, up = rosenbrock_disk()
    r = mma(f, gf, g, jg, x0, lo, up, 120, {"mma_variant": "gcmma"})
    assert r["status"] == "Maximum_Iterations_Exceeded" and r["kkt"] <= 1e-2
    ref = _slsqp(f, gf, g, jg, np.array([0.5, 0.5]), lo, up)
    assert np.allclose(ref, [0.7864, 0.6177], atol=1e-4)          # the textbook optimum
    assert np.max(np.abs(r["x"] - ref)) <= 2e-5
    assert r["f"] == pytest.approx(f(ref), rel=1e-5)
    assert abs(g(r["x"])[0]) <= 1e-6                               # on the disk's edge


def test_subproblem_solution_is_its_own_kkt_point():
    """subsolv's (x, lam) satisfy the subproblem's KKT conditions: approximations built at x_k, checked by hand."""
    rng = np.random.default_rng(3)
    n, m = 7, 3
    x = rng.uniform(1, 2, n)
    span = np.full(n, 2.0)
    low, upp = x - 0.5 * span, x + 0.5 * span
    alfa, beta = np.maximum(low + 0.1 * (x - low), 0.5), np.minimum(upp - 0.1 * (upp - x), 3.0)
    vals = np.array([1.0, -0.2, 0.1, -0.5])
    grads = rng.normal(size=(1 + m, n))
    ap = Approximation(x, low, upp, alfa, beta, vals, grads, np.full(1 + m, 1e-5), span)
    assert np.allclose(ap(x), vals)                                   # exact value at x_k
    h = 1e-6
    fd = np.array([(ap(x + h * e) - ap(x - h * e)) / (2 * h) for e in np.eye(n)]).T
    assert np.allclose(fd, grads, rtol=1e-6, atol=1e-8)               # and exact gradient
    xs, y, z, lam = subsolv(ap, np.full(m, 1e3))
    assert np.all(y <= 1e-8) and np.all(lam >= 0)                     # feasible here: no elastic slack
    gap = ap(xs)[1:] - y
    assert np.all(gap <= 1e-8) and np.max(lam * np.abs(gap)) <= 1e-8
    # stationarity of the Lagrangian in x, where x is inside its move box
    dx = lambda row: ap.p[row] / (ap.upp - xs) ** 2 - ap.q[row] / (xs - ap.low) ** 2   # noqa: E731
    r = dx(0) + sum(lam[i] * dx(1 + i) for i in range(m))
    inside = (xs - alfa > 1e-6) & (beta - xs > 1e-6)
    assert inside.any()
    assert np.max(np.abs(r[inside])) <= 1e-7
    assert np.all(r[~inside & (xs - alfa <= 1e-6)] >= -1e-7) and np.all(r[~inside & (beta - xs <= 1e-6)] <= 1e-7)


def test_a_trial_that_does_not_evaluate_is_halved_towards_the_iterate():
    """g is NaN where x_1..3 < 4.35 (a simulation that fails for thin tubes): two steps are halved, the
    optimum (x_3 = 4.494) is reached; a start where g fails is a Simulation_Failed with the start kept."""
    f, gf, g, jg, x0, lo, up = cantilever()
    fails = lambda x: g(x) if np.all(x[:3] >= 4.35) else np.array([np.nan])    # noqa: E731
    r = mma(f, gf, fails, jg, np.full(5, 9.0), lo, up, 100)
    assert r["success"] and np.allclose(r["x"], mma(f, gf, g, jg, x0, lo, up)["x"], rtol=1e-5)
    assert r["evaluations"] > r["iterations"] + 1
    bad = mma(f, gf, fails, jg, np.full(5, 2.0), lo, up, 100)
    assert bad["status"] == "Simulation_Failed" and not bad["success"] and np.all(bad["x"] == 2.0)


def test_iteration_limit_returns_the_last_iterate():
    f, gf, g, jg, x0, lo, up = cantilever()
    xs = []
    r = mma(f, gf, g, jg, x0, lo, up, 2, None, lambda x, gv: xs.append(x))
    assert r["status"] == "Maximum_Iterations_Exceeded" and not r["success"] and r["iterations"] == 2
    assert len(xs) == 3 and np.all(r["x"] == xs[-1])


@pytest.mark.parametrize("options,word", [({"move": 0}, "move"), ({"move": 1.5}, "move"),
                                          ({"mma_variant": "svanberg"}, "mma_variant"), ({"stepsize": 1}, "stepsize"),
                                          ({"asyincr": 0.9}, "asyincr"), ({"max_inner": 2.5}, "max_inner"),
                                          ({"approximations": "physical"}, "approximations")])
def test_bad_options_name_themselves(options, word):
    with pytest.raises(ValueError, match=word):
        check_options(options)


def test_ten_thousand_variables_in_small_memory_and_time():
    n = 10_000
    a = np.random.default_rng(1).uniform(1, 2, n)
    x_star = np.sqrt(a) * np.mean(np.sqrt(a))      # Lagrange: 1/n = lam a_j / (n x_j^2), constraint active
    tracemalloc.start()
    t0 = time.perf_counter()
    r = mma(lambda x: np.mean(x), lambda x: np.full(n, 1 / n), lambda x: np.array([np.mean(a / x) - 1, np.mean(x) - 5]),
            lambda x: np.vstack([-a / x**2 / n, np.full(n, 1 / n)]), np.full(n, 3.0), np.full(n, 0.1),
            np.full(n, 10.0), 100)
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert r["success"], r
    assert np.max(np.abs(r["x"] - x_star) / x_star) <= 1e-4
    assert r["lam_g"][1] <= 1e-8                     # the mean bound is inactive
    assert peak <= 50e6                              # measured 4.7 MB; one n x n matrix is 800 MB
    assert wall <= 20.0                              # measured 1.5 s on a loaded 2-core machine


def test_kkt_residual_takes_a_bound_only_within_its_tolerance_and_pushed_outwards():
    """Every variable in the interior with r = 1e-7 |grad f|: a residual of 1e-7, not 0 (the former rule counted a
    variable as on its bound when |r_j| dist_j <= tol_kkt |grad f|_inf span_j, so near the optimum every one of them
    did and the stationarity read exactly 0); pushed outwards at 5e-7 of the range from its lower bound it is on it,
    at 2.5e-6 too (its complementarity 2.5e-8 within tol_kkt), at 2e-3 (beyond mma.NEAR_BOUND) or pushed inwards
    it is not."""
    n = 50
    lbx, ubx = np.zeros(n), np.ones(n)
    gf, J, lam = np.ones(n), -np.ones((1, n)), np.array([1.0 - 1e-7])          # r = 1e-7 everywhere
    for norm, expected in (("inf", 1e-7), ("l2", 1e-7)):
        stat, comp, lam_x = kkt_residual(np.full(n, 0.5), gf, np.zeros(1), J, lam, lbx, ubx, norm=norm)
        assert stat == pytest.approx(expected, rel=1e-6) and not np.any(lam_x)
    gf, J, lam = np.array([0.01, 1.0, -0.5]), np.array([[0.0, -1.0, 0.5]]), np.array([1.0])   # r = (0.01, 0, 0)
    stat, comp, lam_x = kkt_residual(np.array([5e-7, 0.5, 0.5]), gf, np.array([0.0]), J, lam, np.zeros(3), np.ones(3))
    assert stat == 0.0 and comp == 0.0 and lam_x[0] == pytest.approx(-0.01)
    stat, _, lam_x = kkt_residual(np.array([2.5e-6, 0.5, 0.5]), gf, np.array([0.0]), J, lam, np.zeros(3), np.ones(3))
    assert stat == 0.0 and lam_x[0] == pytest.approx(-0.01)   # within NEAR_BOUND, |r_1| dist_1 = 2.5e-8 <= tol_kkt
    for x1 in (2e-3, 0.5, 1 - 5e-7):               # off the bound, or on the upper bound but pushed down
        stat, _, lam_x = kkt_residual(np.array([x1, 0.5, 0.5]), gf, np.array([0.0]), J, lam, np.zeros(3), np.ones(3))
        assert stat == pytest.approx(0.01) and lam_x[0] == 0.0


def test_subproblem_puts_its_bound_active_coordinates_on_the_box():
    """A coordinate the subproblem's Lagrangian pushes onto its box bound is returned on it exactly (the interior
    point alone leaves it epsimin / r_j inside: 2.5e-5 of the range at r_j = 4e-5, the robot's 2,000 variables);
    a coordinate whose optimum is inside the box keeps the interior point's value."""
    n = 40
    x = np.full(n, 0.5)
    span = np.ones(n)
    low, upp = x - 0.5 * span, x + 0.5 * span
    alfa, beta = np.full(n, 0.45), np.full(n, 0.55)
    grads = np.vstack([np.full(n, 4e-5), np.zeros(n)])                     # f pushes every x_j down, onto alfa
    grads[0, : n // 2] = 1e-9                                                # ... nearly nothing pushes these
    grads[1, : n // 2] = 0.0
    ap = Approximation(x, low, upp, alfa, beta, np.array([1.0, -1.0]), grads, np.full(2, 1e-5), span)
    xs, y, z, lam = subsolv(ap, np.full(1, 1e3))
    assert np.all(xs[n // 2:] == alfa[n // 2:])
    assert np.all(xs[: n // 2] > alfa[: n // 2] + 1e-3)                      # their optimum is inside the box



def filtered_member(n=50, length=0.6, radius=0.05):
    """The filtered member of the module docstring: (f, grad f, g, jac g, x0, lbx, ubx, W); x scaled by 60 mm."""
    W = uniform_arc_filter("member", n, length, radius).matrix()
    h = length / n
    s = (np.arange(n) + 0.5) * h
    c = np.vstack([(length - s) ** 2, (length - s) ** 4, np.maximum(0.0, 0.3 - np.abs(s - 0.2))])
    c *= np.array([[0.35], [0.5], [0.3]]) / c.sum(axis=1, keepdims=True)     # each g = c.sum() - 1 < 0 at p = 1
    return (lambda x: float(h * np.sum((W @ x) ** 2)), lambda x: W.T @ (2 * h * (W @ x)),
            lambda x: c @ (1 / (W @ x) ** 4) - 1, lambda x: (W.T @ (-4 * c / (W @ x)[None, :] ** 5).T).T,
            np.full(n, 0.8), np.full(n, 1 / 3), np.ones(n), W)


def test_filtered_approximations_converge_where_the_design_space_ones_drift():
    """MMA's approximations in ``p = W x`` reach the KKT point (13 iterations measured) and SLSQP's optimum;
    in ``x`` the same MMA is not stationary after 100 iterations (kkt 5.8e-2 measured, its iterates
    drifting along W's near-null modes with constraint excursions): the reason for casmbs.optim.mma_mapped."""
    f, gf, g, jg, x0, lo, up, W = filtered_member()
    r = mma(f, gf, g, jg, x0, lo, up, 100, None, None, linear_map=W)
    assert r["status"] == "Solve_Succeeded" and r["approximations"] == "filtered", r["status"]
    assert r["iterations"] <= 25 and r["kkt"] <= 1e-6 and r["theta"] <= 1e-6
    ref = minimize(f, x0, jac=gf, bounds=list(zip(lo, up)), method="SLSQP", options={"ftol": 1e-14, "maxiter": 1000},
                   constraints=[{"type": "ineq", "fun": lambda x: -g(x), "jac": lambda x: -jg(x)}])
    assert ref.success and ref.nit > 100                  # 220 measured: ill-conditioned for SQP as well
    assert r["f"] == pytest.approx(ref.fun, rel=1e-7)     # 3e-8 measured
    plain = mma(f, gf, g, jg, x0, lo, up, 100, {"approximations": "design"}, None, linear_map=W)
    # 5.7e-4 measured (5.8e-2 before the subproblem put its bound-active coordinates on the box, mma_interior.onto_box)
    assert plain["status"] == "Maximum_Iterations_Exceeded" and plain["kkt"] > 1e-4
    assert plain["approximations"] == "design"


def _ipopt_member(n):
    """The filtered member's optimum by Ipopt (CasADi, exact Hessian): (f, x); the independent check at n >= 300,
    where SLSQP's dense QPs take minutes."""
    import casadi as ca
    f, _gf, _g, _jg, x0, lo, up, W = filtered_member(n=n)
    h, s = 0.6 / n, (np.arange(n) + 0.5) * 0.6 / n
    c = np.vstack([(0.6 - s) ** 2, (0.6 - s) ** 4, np.maximum(0.0, 0.3 - np.abs(s - 0.2))])
    c *= np.array([[0.35], [0.5], [0.3]]) / c.sum(axis=1, keepdims=True)
    x = ca.SX.sym("x", n)
    p = ca.mtimes(ca.DM(W), x)
    solver = ca.nlpsol("member", "ipopt", {"x": x, "f": h * ca.sumsqr(p), "g": ca.mtimes(ca.DM(c), 1 / p**4) - 1},
                       {"ipopt.tol": 1e-12, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    sol = solver(x0=x0, lbx=lo, ubx=up, ubg=0)
    assert solver.stats()["success"]
    return float(sol["f"]), np.asarray(sol["x"]).ravel()


def test_filtered_approximations_converge_on_a_fine_mesh():
    """300 elements (cond(W) = 4.3e4): the components of p that have converged see the x moves along W's near-null
    modes as sign noise; with Svanberg's rule their asymptotes fell to the floor and x crept (Maximum_Iterations_Exceeded
    at 60 iterations, KKT residual 8.5e-6 measured). With those components' asymptotes kept (mma_mapped.STILL) and
    the filtered subproblem's barrier down to FILTERED_EPSIMIN = 1e-12, MMA meets its KKT test (28 iterations
    measured) at Ipopt's optimum to 1e-6 relative (the problem is flat along those modes: x differs from Ipopt's by
    0.4 of its range, p by 3e-4). At epsimin 1e-9, 255 of the 300 variables sit 1e-3 to 0.5 of their range from the
    bound they are pushed to (``|r_j| dist_j`` 3.7e-7 of ``|grad f|_inf``, the barrier's), a stationarity of 3.6e-4
    from iteration 20 to 200 (measured), which the former test, counting a variable anywhere as on its bound when
    ``|r_j| dist_j`` was within tol_kkt, read as 1e-9 (Solve_Succeeded at 28)."""
    f, gf, g, jg, x0, lo, up, W = filtered_member(n=300)
    r = mma(f, gf, g, jg, x0, lo, up, 60, None, None, linear_map=W)
    assert r["status"] == "Solve_Succeeded" and r["iterations"] <= 45, (r["status"], r["iterations"], r["kkt"])
    f_ref, _ = _ipopt_member(300)
    assert r["theta"] <= 1e-6 and r["f"] == pytest.approx(f_ref, rel=2e-6)
    parked = mma(f, gf, g, jg, x0, lo, up, 30, {"epsimin": 1e-9}, None, linear_map=W)
    assert parked["status"] == "Maximum_Iterations_Exceeded" and parked["kkt"] > 1e-4


def test_an_identity_map_is_the_design_space_method():
    """A filter of radius up to the spacing is W = I: the iterates are those without a map, bit for bit."""
    f, gf, g, jg, x0, lo, up, _ = filtered_member(n=10)
    import scipy.sparse as sp
    a, b = [], []
    ra = mma(f, gf, g, jg, x0, lo, up, 30, None, lambda x, gv: a.append(x), linear_map=sp.identity(10, format="csr"))
    rb = mma(f, gf, g, jg, x0, lo, up, 30, None, lambda x, gv: b.append(x))
    assert ra["approximations"] == "design" and ra["success"]
    assert len(a) == len(b) and all(np.array_equal(u, v) for u, v in zip(a, b))


def test_mapped_subproblem_is_its_own_kkt_point():
    """subsolv_mapped's (x, lam): the subproblem's KKT conditions in x, with the chain rule through W, by hand."""
    rng = np.random.default_rng(5)
    n, m = 30, 2
    W = uniform_arc_filter("m", n, 0.6, 0.07).matrix()
    x = rng.uniform(0.5, 0.9, n)
    span = np.ones(n)
    lmap = LinearMap(W, span)
    p = lmap(x)
    low, upp = p - 0.5 * lmap.span, p + 0.5 * lmap.span
    delta = np.minimum(0.3, lmap.step_bound(p, low, upp))
    alfa, beta = np.maximum(x - delta, 0.0), np.minimum(x + delta, 1.0)
    grads = lmap.gradients(rng.normal(size=(1 + m, n)))
    ap = Approximation(p, low, upp, None, None, np.array([1.0, -0.1, 0.05]), grads, np.full(1 + m, 1e-5), lmap.span)
    xs, y, z, lam = subsolv_mapped(ap, lmap, alfa, beta, np.full(m, 1e3))
    ps = lmap(xs)
    assert np.all(ps > low + 0.1 * (p - low) - 1e-12) and np.all(ps < upp - 0.1 * (upp - p) + 1e-12)
    gap = ap(ps)[1:] - y
    assert np.all(gap <= 1e-8) and np.max(lam * np.abs(gap)) <= 1e-8 and np.all(lam >= 0)
    dp = lambda row: ap.p[row] / (ap.upp - ps) ** 2 - ap.q[row] / (ps - ap.low) ** 2    # noqa: E731
    r = W.T @ (dp(0) + sum(lam[i] * dp(1 + i) for i in range(m)))
    # the interior point leaves r_j = xsi_j - eta_j = epsimin / (x_j - alfa_j) - epsimin / (beta_j - x_j)
    dist = np.minimum(xs - alfa, beta - xs)
    inside = dist > 1e-6
    assert inside.any() and np.max(np.abs(r[inside]) * dist[inside]) <= 2e-9
    assert np.all(r[~inside & (xs - alfa <= 1e-6)] >= -1e-7) and np.all(r[~inside & (beta - xs <= 1e-6)] <= 1e-7)


def test_banded_solve_equals_the_dense_one():
    """spd_solve's banded Cholesky (and its sparse-LU fallback for a wide band) against numpy's solve."""
    import scipy.sparse as sp
    W = uniform_arc_filter("m", 60, 0.6, 0.05).matrix()
    H = W.T @ sp.diags(np.linspace(1, 3, 60)) @ W + sp.identity(60)
    B = np.random.default_rng(2).normal(size=(60, 4))
    np.testing.assert_allclose(spd_solve(H, B), np.linalg.solve(H.toarray(), B), rtol=1e-10, atol=1e-12)
    full = sp.csr_matrix(np.ones((60, 60)) + 60 * np.eye(60))
    np.testing.assert_allclose(spd_solve(full, B), np.linalg.solve(full.toarray(), B), rtol=1e-10)


def test_a_singular_or_misshapen_map_names_itself():
    import scipy.sparse as sp
    with pytest.raises(ValueError, match="singular"):
        LinearMap(sp.csr_matrix(np.ones((3, 3))), np.ones(3))
    with pytest.raises(ValueError, match="must be 3 x 3"):
        LinearMap(sp.identity(4, format="csr"), np.ones(3))


def test_the_design_space_stop_takes_no_complementarity_window():
    """In the design space the subproblem puts its bound-active coordinates on the box, so MMA's own KKT measure
    takes only those as on a bound: a wall 2.3 um above its 1 mm bound (5.7e-4 of its range) pushed down is a
    residual there, as in the final KKT check (bound tolerance 1 um; the 2,000-variable robot's walls 2-30 um above
    it, still moving, were 97 % of that check's residual while MMA's window counted them on the bound); the
    filtered path keeps the window of tol_kkt."""
    from casmbs.optim.mma import _kkt_recorded, check_options
    lbx, ubx = np.zeros(3), np.ones(3)
    gf, J, lam = np.array([1e-3, 1.0, -0.5]), np.array([[0.0, -1.0, 0.5]]), np.array([1.0])    # r = (1e-3, 0, 0)
    x = np.array([5.7e-4, 0.5, 0.5])                  # |r_1| dist_1 = 5.7e-7 <= tol_kkt |grad f|_inf span
    o = check_options({})
    design, _, _ = _kkt_recorded(x, gf, np.zeros(1), J, lam, lbx, ubx, o, [], False)
    filtered, _, _ = _kkt_recorded(x, gf, np.zeros(1), J, lam, lbx, ubx, o, [], True)
    assert design == pytest.approx(1e-3) and filtered == 0.0
