"""The nested method's large-scale drivers (driver=mma|ipopt-lbfgs|auto) on the robot's SMALL variant,
and the KKT check's path without matrices of the design's size squared.

Each driver must reach the filter SQP's optimum (the same NLP, the same exact gradients); the KKT check
with the bound multipliers eliminated must equal the dense NNLS it replaces.
"""
from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from casmbs.design.optimality import bound_eliminated_stationarity, stationarity, stationarity_report
from casmbs.errors import InputError
from casmbs.methods import nested_options
from casmbs.methods.nested import choose_driver, parse_options, solve
from casmbs.report.solve_job import Hooks, resimulate

#: the same optimum by two drivers: relative difference per diameter (both stop at KKT residuals <= 1e-6)
SAME_DESIGN_RTOL = 1e-5
LIMIT_MM = 1.0


@pytest.fixture(scope="module")
def solved(small):
    cache = {}

    def get(formulation="eq22", auto_max=None, **options):
        key = (formulation, auto_max, tuple(sorted(options.items())))
        if key not in cache:
            lines = []
            hooks = Hooks(progress=lines.append)
            hooks.lines = lines
            saved = nested_options.AUTO_SQP_MAX_DESIGN
            nested_options.AUTO_SQP_MAX_DESIGN = saved if auto_max is None else auto_max
            try:
                r = solve(small, formulation, small.design0, {k: str(v) for k, v in options.items()}, hooks)
            finally:
                nested_options.AUTO_SQP_MAX_DESIGN = saved
            cache[key] = (r, hooks)
        return cache[key]
    return get


def test_auto_is_the_filter_sqp_at_few_variables_and_mma_above(solved):
    sqp, _ = solved()
    assert sqp.success and sqp.extra["driver"] == "sqp"
    assert sqp.extra["driver_choice"] == "auto: 4 design variable(s), at most 100"
    assert choose_driver("auto", 101) == ("mma", "auto: 101 design variable(s), more than 100")
    assert choose_driver("ipopt-lbfgs", 5000)[0] == "ipopt-lbfgs"
    own, _ = parse_options({}, fd=False, n_design=2000)
    assert own["driver"] == "mma"


def test_mma_reaches_the_filter_sqps_optimum(small, solved):
    ref, _ = solved()
    r, hooks = solved(auto_max=3)             # auto above 3 variables: the robot's 4 take MMA
    assert r.success, r.message
    assert r.extra["driver"] == "mma" and r.extra["driver_choice"].startswith("auto: 4 design variable(s), more than 3")
    assert np.max(np.abs(r.design - ref.design) / ref.design) <= SAME_DESIGN_RTOL
    assert r.mass_kg == pytest.approx(ref.mass_kg, rel=1e-7)
    assert r.extra["driver_kkt"]["stationarity_rel"] <= 1e-5
    assert r.extra["mma"]["variant"] == "mma" and r.extra["mma"]["kkt_residual"] <= 1e-6
    assert r.dynamic_simulations <= 2 * ref.dynamic_simulations     # measured 12 against the SQP's 13
    check = resimulate(small, "eq22", r.design)
    assert LIMIT_MM * (1 - 1e-4) <= check["max_mm"] <= LIMIT_MM * (1 + 1e-5)
    # progress as the other drivers: a header naming the choice, one line and one history entry per iterate
    assert "driver mma (auto: 4 design variable(s), more than 3)" in hooks.lines[0]
    assert [h["iteration"] for h in r.history] == list(range(r.iterations + 1))
    assert sum("nested iter" in line for line in hooks.lines) == r.iterations + 1


@pytest.mark.parametrize("options", [{"driver": "ipopt-lbfgs"},
                                     pytest.param({"driver": "mma", "mma_variant": "gcmma"}, marks=pytest.mark.slow)])
def test_gcmma_and_ipopt_lbfgs_reach_it_too(solved, options):
    ref, _ = solved()
    r, _ = solved(**options)
    assert r.success, r.message
    assert r.extra["driver"] == options["driver"] and r.extra["driver_choice"].startswith("forced")
    assert np.max(np.abs(r.design - ref.design) / ref.design) <= SAME_DESIGN_RTOL


def test_mma_on_the_ks_aggregate_with_adjoint_gradients(solved):
    """One KS constraint over every step, its gradient by the discrete adjoint: MMA and the SQP agree."""
    opts = {"aggregate": "ks", "ks_rho": 50, "every_step": "true", "gradients": "adjoint"}
    ref, _ = solved(**opts)
    r, _ = solved(**opts, driver="mma")
    assert ref.success and r.success, (ref.message, r.message)
    assert r.extra["constraint_values"] == 1 and r.extra["gradients"] == "discrete_adjoint"
    assert np.max(np.abs(r.design - ref.design) / ref.design) <= SAME_DESIGN_RTOL


def test_an_early_stop_returns_its_status_and_last_iterate(solved):
    r, _ = solved(driver="mma", max_iter=2)
    assert not r.success and r.status == "Maximum_Iterations_Exceeded" and r.iterations == 2
    assert np.allclose(r.design, r.history[-1]["design_si"], rtol=0, atol=0)
    assert "Maximum_Iterations_Exceeded in the main phase after 2 iterations: iteration limit reached" in r.message
    assert "restoration" not in r.message


@pytest.mark.parametrize("options,word", [
    ({"driver": "mma", "move": "2"}, "'move'"),
    ({"driver": "mma", "mma_variant": "cmma"}, "mma_variant"),
    ({"driver": "mma", "step_bound": "0.3"}, "'step_bound': unknown for driver 'mma'"),
    ({"driver": "sqp", "move": "0.3"}, "'move': unknown for driver 'sqp'"),
    ({"driver": "auto", "tol_kkt": "-1"}, "tol_kkt"),
    ({"driver": "auto", "nonsense": "1"}, "'nonsense': unknown for driver 'auto'"),
    ({"driver": "ipopt-lbfgs", "hessian_approximation": "exact"}, "limited-memory"),
    ({"driver": "lbfgs"}, "'driver'"),
])
def test_bad_driver_options_fail_before_any_build(options, word):
    with pytest.raises(InputError, match=word):
        parse_options(options, fd=False)


def test_auto_checks_the_options_of_the_driver_it_picks():
    parse_options({"move": "0.2", "step_bound": "0.3"}, fd=False)      # auto, n unknown: each known to one
    with pytest.raises(InputError, match="'step_bound': unknown for driver 'mma'"):
        parse_options({"step_bound": "0.3"}, fd=False, n_design=500)
    with pytest.raises(InputError, match="'move': unknown for driver 'sqp'"):
        parse_options({"move": "0.3"}, fd=False, n_design=4)


@pytest.mark.parametrize("seed", range(12))
def test_bound_elimination_equals_the_dense_nnls(seed):
    rng = np.random.default_rng(seed)
    n, k = 30, int(rng.integers(0, 5))
    G = rng.normal(size=(k, n))
    lo = rng.choice(n, 8, replace=False)
    up = np.setdiff1d(rng.choice(n, 8, replace=False), lo)
    nu = np.zeros(n)
    nu[lo], nu[up] = np.abs(rng.normal(size=lo.size)), -np.abs(rng.normal(size=up.size))
    g = -(G.T @ (np.abs(rng.normal(size=k)) * (rng.random(k) < 0.7))) + nu + 0.3 * (seed % 2) * rng.normal(size=n)
    A = np.array([G[i] for i in range(k)] + [-np.eye(n)[v] for v in lo] + [np.eye(n)[v] for v in up]).T
    m_dense, rel_dense, abs_dense = stationarity(g, A)
    mult, rel, ab, info = bound_eliminated_stationarity(g, G, lo, up)
    assert info["converged"]
    assert ab == pytest.approx(abs_dense, rel=1e-9, abs=1e-12) and rel == pytest.approx(rel_dense, rel=1e-9, abs=1e-12)
    assert np.all(mult >= 0) and mult.size == A.shape[1]
    assert np.linalg.norm(g + A @ mult) == pytest.approx(ab, rel=1e-9, abs=1e-12)   # the multipliers give it
    # one active-set step only: L-BFGS-B finishes (measured within 1.6e-9 of the dense residual)
    *_, ab1, info1 = bound_eliminated_stationarity(g, G, lo, up, max_iter=1)
    assert info1["converged"] and ab1 == pytest.approx(abs_dense, rel=1e-7, abs=1e-8)


def test_kkt_report_at_twenty_thousand_variables_needs_no_square_matrix():
    """A KKT point by construction: half the variables on a bound, two active constraints (one inactive)."""
    n = 20_000
    rng = np.random.default_rng(7)
    J = rng.normal(size=(3, n))
    lam = np.array([0.7, 0.0, 1.3])
    lower, upper = np.zeros(n), np.ones(n)
    design = rng.uniform(0.2, 0.8, n)
    on_lo, on_up = np.arange(0, n // 2, 2), np.arange(1, n // 2, 2)
    design[on_lo], design[on_up] = 0.0, 1.0
    r = np.zeros(n)
    r[on_lo], r[on_up] = rng.uniform(0.1, 1, on_lo.size), -rng.uniform(0.1, 1, on_up.size)
    grad_m = r - J.T @ lam               # grad m + J^T lam = r, absorbed by the bounds' multipliers
    C = np.array([1.0, 0.5, 1.0])
    tracemalloc.start()
    t0 = time.perf_counter()
    rep = stationarity_report(grad_m, C, J, 1.0, design, lower, upper, np.array([0.0, 0.1, 0.2]))
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    posed = rep["at_limit"]
    assert posed["active_indices"] == [0, 2]
    assert posed["stationarity"] <= 1e-12 and posed["nnls"]["converged"] is True     # a JSON boolean
    assert np.allclose(posed["multipliers_kg_per_m"], lam[[0, 2]], rtol=1e-9)
    assert len(posed["lower_bounds_active"]) == on_lo.size and len(posed["upper_bounds_active"]) == on_up.size
    assert peak <= 100e6              # the dense NNLS: a 20,000 x 10,002 matrix, 1.6 GB
    assert wall <= 20.0


@pytest.fixture(scope="module")
def filtered_small(robot):
    """The SMALL robot at 5 design elements per link, filter radius 0.15 m (above the 0.12 m spacing: W is
    not the identity), diameters only: 10 variables."""
    return robot.build(**dict(robot.SMALL, design_elements=5, filter_radius=0.15))


@pytest.mark.slow
def test_mma_with_a_filter_approximates_in_the_filtered_design(filtered_small):
    """driver=mma passes the problem's W (casmbs.optim.mma_mapped) and reaches the filter SQP's optimum
    (13 s CPU for both solves, measured on a loaded machine)."""
    pb = filtered_small
    ref = solve(pb, "eq22", pb.design0, {"driver": "sqp"}, Hooks())
    r = solve(pb, "eq22", pb.design0, {"driver": "mma"}, Hooks())
    assert ref.success and r.success, (ref.message, r.message)
    assert r.extra["mma"]["approximations"] == "filtered" and r.extra["mma"]["kkt_residual"] <= 1e-6
    assert r.mass_kg == pytest.approx(ref.mass_kg, rel=1e-6)
    dp, dp_ref = pb.physical_design(r.design), pb.physical_design(ref.design)
    assert np.max(np.abs(dp - dp_ref) / dp_ref) <= SAME_DESIGN_RTOL
    assert r.extra["driver_kkt"]["stationarity_rel"] <= 1e-5


def test_mma_driver_passes_the_filter_in_scaled_variables():
    """The nested MMA driver hands mma() the problem's W as ``D^-1 W D`` (x = d / d_ref; W itself where the
    scales agree): a model stand-in whose functions see x only through ``D^-1 W D x`` (the filtered member
    of tests/test_mma.py) converges in the filtered approximations."""
    import types

    import scipy.sparse as sp

    from casmbs.methods.nested_drivers import _mma, scaled_filter
    from test_mma import filtered_member

    f, gf, g, jg, x0, lo, up, W = filtered_member()
    problem = types.SimpleNamespace(filter_matrix=lambda: W)
    same = types.SimpleNamespace(problem=problem, d_ref=np.full(x0.size, 0.06))
    assert abs(scaled_filter(same) - W).max() <= 1e-15
    model = types.SimpleNamespace(problem=problem, d_ref=np.linspace(0.05, 0.07, x0.size))
    Ws = sp.diags(1 / model.d_ref) @ W @ sp.diags(model.d_ref)
    assert abs(scaled_filter(model) - Ws).max() <= 1e-15 and abs(Ws - W).max() > 1e-3
    M = np.linalg.solve(W.toarray(), Ws.toarray())         # f(M x) = F(W M x) = F(Ws x)
    model.f_expr, model.grad_f = (lambda x: f(M @ x)), (lambda x: M.T @ gf(M @ x))
    model.g, model.jac_g = (lambda x: g(M @ x) + 1.0), (lambda x: jg(M @ x) @ M)
    seen = []
    out = _mma(model, {"max_iter": 100}, {}, x0, lo, up, lambda x, gv: seen.append(gv))
    assert out["approximations"] == "filtered" and out["status"] == "Solve_Succeeded", out["status"]
    assert len(seen) == out["iterations"] + 1 and out["iterations"] <= 30
