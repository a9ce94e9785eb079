"""The discrete adjoint (casmbs.design.adjoint) against the forward recursion and central differences.

SMALL problems: the robot's Eq. (22) (a displacement measure) and a stress measure
(casmbs.design.stress.stress_ratios on the robot; the slider-crank's ``stress`` formulation),
at 4 and at 40 design variables (``design_elements=10, wall_design=true``). The adjoint and the
forward recursion differentiate the same discrete equations at the same roots: they agree to
round-off (measured 1e-12 to 3e-11 relative). Against five-point central differences the
tolerance is the issue's 1e-6 relative; at 40 variables the differences run for every fifth
variable (8 columns, 32 simulations), the whole gradient against the forward recursion.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design import adjoint
from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import Formulation, load_problem_module
from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
from casmbs.design.stress import stress_ratios
from casmbs.errors import InputError

from conftest import ROOT

#: adjoint against forward: the same equations at the same roots (measured <= 3e-11 relative)
ROUND_OFF_REL = 1e-9
#: exact against central differences (the issue's requirement)
FD_REL_TOL = 1e-6
#: relative five-point step (tests/test_sensitivities.py: the noise floor of 1e-6 is near 1e-6)
FD_STEP = 1e-4
#: allowable stress of the robot's stress measure (Pa): only a scale here
ALLOWABLE = 100e6
KS = Aggregation("ks", 50.0, every_step=True)


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


def robot_problem(robot, **overrides):
    """The SMALL robot with a stress formulation ``stress`` (sigma / allowable per end section) added."""
    pb = robot.build(**robot.SMALL, **overrides)
    from casmbs.fem.assembly import assemble
    f = pb.formulation("eq22")
    pb.formulations["stress"] = Formulation("stress", "extreme-fibre stress / allowable", f.t_end, f.instants,
                                            stress_ratios(assemble(pb.model), ALLOWABLE), 1.0, uses_design=True)
    return pb


@pytest.fixture(scope="module")
def robot4(robot):
    return robot_problem(robot)


@pytest.fixture(scope="module")
def robot40(robot):
    return robot_problem(robot, design_elements=10, wall_design=True)


def _check(ev, design, fd_columns=None, forward=True):
    """Adjoint J at ``design``; asserts its agreement with the forward recursion (``forward``) and with
    central differences (in ``fd_columns``, default all)."""
    J_adj = ev.jacobian(design, "discrete_adjoint")
    assert J_adj.shape == (ev.n_instants, design.size)
    if forward:
        assert rel(J_adj, ev.jacobian(design, "forward")) <= ROUND_OFF_REL
    cols = list(range(design.size)) if fd_columns is None else list(fd_columns)
    sub = design[cols]

    def values(x):
        d = design.copy()
        d[cols] = x
        return ev.values(d)

    fd = central_differences(values, sub, FD_STEP)
    for k, j in enumerate(cols):
        assert np.max(np.abs(J_adj[:, j])) > 0, j           # every variable moves the response
    assert rel(J_adj[:, cols], fd) <= FD_REL_TOL
    return J_adj


@pytest.mark.parametrize("aggregation", [None, KS], ids=["instants", "ks_every_step"])
def test_robot_eq22_4_variables(robot4, aggregation):
    ev = ConstraintSensitivities(robot4, "eq22", aggregation=aggregation)
    _check(ev, np.array([45.40, 32.76, 37.99, 26.83]) * 1e-3)


def test_robot_stress_4_variables(robot4):
    """A measure that depends on the design (Formulation.uses_design), per end section and instant."""
    ev = ConstraintSensitivities(robot4, "stress")
    assert ev.n_instants == 8 * len(robot4.formulation("stress").instants)
    _check(ev, robot4.design0)


@pytest.mark.parametrize("formulation", ["eq22", "stress"])
def test_robot_40_variables(robot40, formulation):
    """40 variables (diameter and wall of 20 elements), KS over every step of the whole measure (one value):
    against central differences in 8 of the columns, and (eq22) the whole gradient against the forward
    recursion (its kernel build for 40 directions is the slow part of this file; the stress measure's
    agreement with the forward recursion is checked at 4 variables)."""
    ev = ConstraintSensitivities(robot40, formulation, aggregation=KS)
    assert robot40.design0.size == 40
    _check(ev, robot40.design0, fd_columns=range(0, 40, 5), forward=formulation == "eq22")


def test_component_aggregates(robot4):
    """KS per end section of the stress measure (8 values, 8 seeds of one backward sweep)."""
    ev = ConstraintSensitivities(robot4, "stress", aggregation=Aggregation("ks", 50.0, True, "component"))
    assert ev.n_instants == 8
    _check(ev, robot4.design0, fd_columns=[0, 3])


def test_slider_crank_stress_weighted_sum():
    """The slider-crank's own stress formulation (512 values): the adjoint of one weighted sum of all of
    them (one seed) equals the weights times the forward Jacobian."""
    mod = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
    pb = mod.build(**mod.SMALL)
    ev = ConstraintSensitivities(pb, "stress")
    d = pb.design0
    X = ev.trajectory(d)
    w = np.random.default_rng(0).uniform(0.5, 1.5, ev.n_instants)
    Xs, ds = ca.MX.sym("X", *X.shape), ca.MX.sym("d", d.size)
    wsum = ca.Function("wsum", [Xs, ds], [ca.dot(ca.DM(w), ev.from_trajectory(Xs, ds))])
    f, g = adjoint.adjoint_function(ev.sim, wsum)(X, d)
    J = ev.jacobian(d, "forward")
    assert float(f) == pytest.approx(float(w @ ev.values(d)), rel=1e-14)
    assert rel(np.asarray(g).ravel(), w @ J) <= ROUND_OFF_REL


def test_full_coordinates_agree_with_reduced(robot4):
    """The full-coordinate adjoint (multipliers kept) against the reduced one: to the roots' accuracy, as
    the two forward recursions (tests/test_sensitivities.py: 1e-9)."""
    ev = ConstraintSensitivities(robot4, "eq22")
    d = robot4.design0
    X = ev.trajectory(d)
    J = {c: np.asarray(adjoint.adjoint_function(ev.sim, ev.from_trajectory, c)(X, d)[1]) for c in ("reduced", "full")}
    assert rel(J["full"], J["reduced"]) <= 1e-9


def test_initial_sensitivity_equals_casadi_derivative(robot4):
    """dx_0/dd of the static start by the implicit function theorem equals CasADi's derivative of
    ``initial_state`` in the positions (both by the refined solve of the static Jacobian, cond 1e10: measured
    2.5e-14 relative; 1.2e-8 when the rootfinder's own derivative was taken) and the multipliers (measured
    1.1e-12; 4.8e-13 before, when both carried the same unrefined error);
    in the accelerations, which vanish at static equilibrium up to the solver's tolerance, both are
    below 1e-4 m/s^2 per m."""
    ev = ConstraintSensitivities(robot4, "eq22")
    d = robot4.design0
    dm = ca.MX.sym("d", d.size)
    A = np.asarray(ca.Function("S0", [dm], [ca.jacobian(ev.sim.initial_state(dm), dm)])(d))
    B = np.asarray(adjoint.initial_sensitivity(ev.sim)(d))
    sl = ev.sim.layout.slices()
    assert rel(B[sl["q"]], A[sl["q"]]) <= 1e-11
    assert rel(B[sl["mu"]], A[sl["mu"]]) <= 1e-9
    assert np.max(np.abs(B[sl["acc"]])) <= 1e-4 and np.max(np.abs(A[sl["acc"]])) <= 1e-4
    assert np.all(B[sl["v"]] == 0)


def test_initial_sensitivity_does_not_follow_the_roots_last_bits(robot4):
    """dq_0/dd at a start moved by one ulp per coordinate (as the compiled start's root is from the VM's) moves
    by round-off: the static Jacobian (cond 1e10) is solved by a sparse LU refined once (measured 2.5e-13 to
    2.4e-12 relative over three perturbations; 5e-9 to 1e-8 by the unrefined QR, which made the discrete
    adjoint at the compiled start's root and the forward recursion at the VM's differ by 1e-9)."""
    ev = ConstraintSensitivities(robot4, "eq22")
    d, sim = robot4.design0, ev.sim
    S0 = adjoint.initial_sensitivity(sim, from_state=True)
    x0 = np.asarray(sim.initial_state(d)).ravel()
    q = sim.layout.slices()["q"]
    A = np.asarray(S0(d, x0))[q]
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = x0.copy()
        x[q] *= 1 + np.finfo(float).eps * rng.choice([-1.0, 1.0], size=x[q].size)
        assert np.any(x != x0)
        assert rel(np.asarray(S0(d, x))[q], A) <= 1e-11


def test_compiled_sweep_equals_mapaccum(robot4):
    """The compiled backward sweep (casmbs.design.adjoint_sweep: direct solves, and the transposed chord
    iteration) against the mapaccum sweep of one kernel per step: the same equations, to round-off."""
    from casmbs import codegen
    if codegen.compiler() is None or codegen.env_compile_option() is False:
        pytest.skip("the compiled adjoint sweep needs a C compiler (none found, or CASMBS_COMPILE=0)")
    ev = ConstraintSensitivities(robot4, "stress", aggregation=Aggregation("ks", 50.0, True, "component"))
    d = robot4.design0
    X = ev.trajectory(d)
    assert 1 < ev.n_instants <= adjoint.adjoint_sweep.MAX_SEEDS      # several seeds in one sweep
    J = {s: np.asarray(adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep=s)(X, d)[1])
         for s in ("compiled", "mapaccum")}
    chord = adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep="compiled", options=[1e-13, 0.5, 8, 0])
    assert rel(J["compiled"], J["mapaccum"]) <= ROUND_OFF_REL
    assert rel(np.asarray(chord(X, d)[1]), J["mapaccum"]) <= ROUND_OFF_REL


def test_compiled_sweep_more_seeds_than_one_product(robot4):
    """More values than one reverse product takes (Eq. 22's 11 instants on the SMALL robot, MAX_SEEDS = 8):
    the compiled sweep pads the seeds to 16 and runs the products in two blocks; equal to the mapaccum
    sweep to round-off (measured 5.6e-13 relative; before the padding, sweep='compiled' refused them)."""
    from casmbs import codegen
    if codegen.compiler() is None or codegen.env_compile_option() is False:
        pytest.skip("the compiled adjoint sweep needs a C compiler (none found, or CASMBS_COMPILE=0)")
    ev = ConstraintSensitivities(robot4, "eq22")
    d = 0.9 * robot4.design0
    X = ev.trajectory(d)
    assert adjoint.adjoint_sweep.MAX_SEEDS < ev.n_instants
    J = {s: np.asarray(adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep=s)(X, d)[1])
         for s in ("compiled", "mapaccum")}
    assert J["compiled"].shape == (ev.n_instants, d.size)
    assert rel(J["compiled"], J["mapaccum"]) <= ROUND_OFF_REL


def test_padded_seeds():
    sweep = adjoint.adjoint_sweep
    assert [sweep.padded_seeds(n) for n in (1, 8, 9, 16, 67)] == [1, 8, 16, 16, 72]
    assert [sweep.vjp_seeds(n) for n in (1, 8, 9, 72)] == [1, 8, 8, 8]
    with pytest.raises(ValueError, match="multiple"):
        sweep.sweep_source(10, 2, 1, 12, 3, (1, 1))


def test_compiled_sweep_statistics(robot4):
    """Direct solves: one Jacobian and one reverse product per step; the chord iteration: fewer
    Jacobians, at least one product per step."""
    from casmbs import codegen
    from casmbs.dynamics.reduced import reduced_coordinates
    if codegen.compiler() is None or codegen.env_compile_option() is False:
        pytest.skip("the compiled adjoint sweep needs a C compiler (none found, or CASMBS_COMPILE=0)")
    ev = ConstraintSensitivities(robot4, "eq22")
    sim, d = ev.sim, robot4.design0
    X = ev.trajectory(d)
    rc = reduced_coordinates(sim.system)
    sweep = adjoint.adjoint_sweep.sweep_function(sim, rc, 1, build=True)      # SMALL: below COMPILE_MIN_STEPS
    N = len(sim.t) - 1
    G = ca.DM(np.random.default_rng(1).standard_normal((4 * rc.n_red, N + 1)))
    args = (X, G, ca.DM(sim.t[1:]), ca.DM(np.diff(sim.t)), d)
    direct = np.asarray(sweep(*args, adjoint.adjoint_sweep.default_options())[2]).ravel()
    chord = np.asarray(sweep(*args, ca.DM([1e-13, 0.9, 20, 0]))[2]).ravel()
    assert direct[:4].tolist() == [N, N, 1, 0]
    assert chord[3] == 0 and chord[0] < N and chord[1] >= N


def test_sweep_input_errors(robot4):
    ev = ConstraintSensitivities(robot4, "eq22", aggregation=KS)
    with pytest.raises(InputError, match="sweep"):
        adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep="fast")
    with pytest.raises(InputError, match="compiled"):
        adjoint.adjoint_function(ev.sim, ev.from_trajectory, coordinates="full", sweep="compiled")


def test_bandwidths():
    sp = ca.Sparsity.triplet(4, 4, [0, 1, 3, 0, 2], [0, 0, 1, 2, 2])
    assert adjoint.adjoint_sweep.bandwidths(sp) == (2, 2)
    assert adjoint.adjoint_sweep.bandwidths(ca.Sparsity.diag(3)) == (0, 0)


def test_banded_lu_against_numpy(tmp_path):
    """The sweep's banded LU with partial pivoting (casmbs.design.adjoint_sweep; band storage, as LAPACK's
    dgbtrf) on banded matrices whose small diagonal forces row interchanges, against numpy's dense solve."""
    import ctypes
    import subprocess
    from casmbs import codegen
    cc = codegen.compiler()
    if cc is None:
        pytest.skip("the compiled adjoint sweep needs a C compiler (none found, or CASMBS_COMPILE=0)")
    src = adjoint.adjoint_sweep._SOURCE
    lu = src[src.index("/* LU with partial pivoting"):src.index("static casadi_real as_norm_inf")]
    n, bl, bu = 12, 2, 3
    c = (f"#include <math.h>\ntypedef double casadi_real;\ntypedef long long casadi_int;\n"
         f"#define AS_BL {bl}\n#define AS_BU {bu}\n{lu}\n"
         "int solve(double* A, casadi_int n, casadi_int* piv, double* b) {\n"
         "  if (as_lu(A, n, piv)) return 1; as_lu_solve(A, n, piv, b); return 0; }\n")
    (tmp_path / "lu.c").write_text(c)
    subprocess.run([cc, "-O1", "-fPIC", "-shared", str(tmp_path / "lu.c"), "-o", str(tmp_path / "lu.so"), "-lm"],
                   check=True)
    lib = ctypes.CDLL(str(tmp_path / "lu.so"))
    rng = np.random.default_rng(3)
    for trial in range(5):
        A = rng.standard_normal((n, n))
        A[np.subtract.outer(np.arange(n), np.arange(n)) > bl] = 0        # below the lower band
        A[np.subtract.outer(np.arange(n), np.arange(n)) < -bu] = 0       # above the upper band
        A[np.diag_indices(n)] *= 1e-3                                     # pivoting inside the band
        b = rng.standard_normal(n)
        Af, x = np.zeros((2 * bl + bu + 1, n), order="F"), b.copy()      # LAPACK's band storage
        i, j = np.nonzero(np.ones((n, n)))
        inside = (i - j <= bl) & (j - i <= bu)
        Af[(i - j + bl + bu)[inside], j[inside]] = A[i[inside], j[inside]]
        piv = np.zeros(n, dtype=np.int64)
        dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_longlong)
        assert lib.solve(Af.ctypes.data_as(dp), ctypes.c_longlong(n), piv.ctypes.data_as(ip), x.ctypes.data_as(dp)) == 0
        assert np.any(piv != np.arange(n))                                # rows were interchanged
        assert rel(x, np.linalg.solve(A, b)) <= 1e-12


def test_robot_40_variables_compiled_sweep(robot40):
    """The compiled sweep at 40 variables (rho_y banded, r = 60) against the mapaccum sweep (round-off)
    and central differences in three columns; forced, because a short run uses it only from the cache."""
    from casmbs import codegen
    if codegen.compiler() is None or codegen.env_compile_option() is False:
        pytest.skip("the compiled adjoint sweep needs a C compiler (none found, or CASMBS_COMPILE=0)")
    ev = ConstraintSensitivities(robot40, "eq22", aggregation=KS)
    d = robot40.design0
    X = ev.trajectory(d)
    mapaccum = np.asarray(adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep="mapaccum")(X, d)[1])
    ev._functions["discrete_adjoint"] = adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep="compiled")
    J = _check(ev, d, fd_columns=[0, 17, 39], forward=False)
    assert rel(J, mapaccum) <= ROUND_OFF_REL
