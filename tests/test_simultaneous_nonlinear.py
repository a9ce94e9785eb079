"""The simultaneous method with nonlinear joints: their rows and multipliers in the NLP.

Two mechanisms: the luffing boom (problems/luffing_boom.py, SMALL: a distance-joint cylinder as the
drive) and a slider-crank whose slider guide rocks with a driven node (``Prismatic(frame=...)``, built
here on the slider-crank's data). Each at a fixed design: the NLP's rows hold on the simulator's
trajectory and the block solves equal a sparse LU; then both solvers (condensed SQP, Ipopt) reach
nested's optimum. Unsupported combinations are refused before any simulation.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from conftest import ROOT
from casmbs.design.problem import Body, DesignProblem, Formulation, load_problem_module
from casmbs.design.responses import simulator_for
from casmbs.dynamics.rigid import Outputs, solve_rigid
from casmbs.dynamics.simulate import uniform_grid
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.model import Model
from casmbs.fem.sections import Material, SolidRectangle
from casmbs.methods import get_method
from casmbs.methods import simultaneous as simultaneous_module
from casmbs.methods.condensed import _NLP
from casmbs.methods.trajectory_blocks import TrajectoryBlocks
from casmbs.methods.transcription import TranscriptionOptions, transcribe
from casmbs.report.solve_job import Hooks, resimulate

VM = {"transcription.jit": "no"}
BOOM = load_problem_module(str(ROOT / "problems" / "luffing_boom.py"))
CRANK = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
#: simultaneous against nested, relative in mass (both converged to ~1e-8 in their own measures)
MASS_RTOL = 1e-6


def rocking_slider_crank(**overrides) -> DesignProblem:
    """The slider-crank (problems/slider_crank.py, its TINY grid) with the slider guide fixed in the frame
    of a node G at the origin whose rotation is driven, theta_G(t) = 0.01 (1 - cos(2 pi t / 0.02 s)) rad:
    ``Prismatic(C, (1, 0), point=(0, 0), frame=G)`` (not linear). Rod heights h1, h2 (m), start 9.5 mm.

    The rocking makes the feasible set non-convex (the critical instant jumps from 0.016-0.018 s to
    0.044 s along the segment between two KKT points, 0.17458 kg at (9.20, 9.28) mm and 0.18651 kg at
    (9.82, 9.93) mm): nested from 8 mm reaches the first, both simultaneous solvers from the scaled start
    (10 mm) the second. From the common feasible start 9.5 mm every method reaches the first."""
    p = {**CRANK.PARAMS, "h": 4e-4, "t_ramp": 0.02, "t_end": 0.044, "output_dt": 2e-3, **overrides}
    r, L, n_el = p["crank_length"], p["rod_length"], 4
    model = Model(gravity=(0.0, 0.0))
    names = [f"R_{i}" for i in range(n_el + 1)]
    for i, nm in enumerate(names):
        model.add_node(nm, r + L * i / n_el, 0.0, 0.0)
    model.add_node("G", 0.0, 0.0, 0.0)
    section = SolidRectangle(Material(p["E"], p["nu"], p["rho"]), b=p["width"])
    for k in (1, 2):
        model.add_design_variable(f"h{k}")
    for i in range(n_el):
        model.add_beam(f"rod_e{i}", names[i], names[i + 1], section, design=f"h{i // 2 + 1}")
    B, C, mid = names[0], names[-1], names[n_el // 2]
    model.add_point_mass("slider", C, p["slider_mass"])
    phi = CRANK.crank_angle(p)
    model.prescribe_position(B, lambda t: r * ca.cos(phi(t)), lambda t: r * ca.sin(phi(t)), "crank pin B")
    model.pin_ground("G", "guide pivot")
    model.prescribe_rotation("G", lambda t: 0.01 * (1 - ca.cos(2 * math.pi * t / 0.02)), "guide rocking")
    model.prismatic(C, (1.0, 0.0), point=(0.0, 0.0), frame="G", name="slider guide C")
    assert not model.constraints[-1].linear
    out = Outputs(model, solve_rigid(model, uniform_grid(p["h"], p["t_end"])))
    dmid = out.deflection(mid, (0.0, 1.0))
    instants = tuple(round(k * p["output_dt"], 12) for k in range(1, int(round(p["t_end"] / p["output_dt"])) + 1))
    form = Formulation("mid_deflection", "|midpoint deflection from the rigid chord| <= limit", p["t_end"], instants,
                       lambda q, t: ca.fabs(dmid(q, t)), p["limit"], ("dmid",))
    return DesignProblem(name="rocking_slider_crank", model=model, h=p["h"], rho_inf=p["rho_inf"], start="static",
                         design0=np.full(2, 0.0095), lower=np.full(2, p["h_min"]), upper=np.full(2, p["h_max"]),
                         formulations={"mid_deflection": form}, outputs={"dmid": dmid},
                         bodies=(Body("rod", tuple(names), tuple(f"rod_e{i}" for i in range(n_el))),), params=p)


CASES = {"boom": (lambda: BOOM.build(**BOOM.SMALL), "tip"),
         "rocking_slider_crank": (rocking_slider_crank, "mid_deflection")}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    build, formulation = CASES[request.param]
    problem = build()
    system = assemble(problem.model)
    reference = simulator_for(problem, formulation, system).run(problem.design0)
    tr = transcribe(problem, formulation, reference, system, TranscriptionOptions(jit="no", compiled_rows=True))
    blocks = TrajectoryBlocks(tr)
    return problem, formulation, system, reference, tr, blocks, _NLP(tr, blocks)


def test_the_nlp_holds_on_the_simulation_with_its_multipliers(case):
    """Measured at the simulator's trajectory: equality rows 5.6e-12 (boom), 1.6e-10 (slider-crank; the
    simulator accepts a step residual up to 1e-9, STEP_CHECK_TOL); the multipliers from the NLP's variables
    equal the simulator's to 1.3e-8 N of 1440 N (boom) and 1.3e-6 N of 1093 N (slider-crank)."""
    problem, formulation, system, reference, tr, blocks, nlp = case
    assert tr.layout.n_mu == 1
    f, g, gf = nlp.values(tr.x0)
    assert blocks.eq_rows.size == blocks.z_cols.size                  # c_z square
    assert np.abs(g[blocks.eq_rows]).max() < 1e-9
    lam = tr.layout.lam(tr.x0, system)
    assert np.abs(lam - reference.lam).max() < 1e-8 * np.abs(reference.lam).max()
    assert np.abs(tr.layout.from_trajectory(reference, tr.params) - tr.x0).max() < 1e-12


def test_block_solves_equal_a_sparse_lu(case):
    *_, tr, blocks, nlp = case
    rng = np.random.default_rng(7)
    w = tr.x0 + 0.05 * rng.normal(size=tr.x0.size)
    jnz = nlp.jacobian(w)
    rows, cols = (np.asarray(v) for v in tr.jac_g.sparsity_out(1).get_triplet())
    Jz = sp.csr_matrix((jnz, (rows, cols)), shape=(tr.lbg.size, tr.x0.size))[blocks.eq_rows][:, blocks.z_cols]
    blocks.factor(jnz)
    assert blocks.factors[0] == "kron"               # the Newmark blocks keep their Kronecker form
    lu = spl.splu(Jz.tocsc())
    b = rng.normal(size=(blocks.eq_rows.size, 2))
    ref = lu.solve(b)
    assert np.abs(blocks.solve(b) - ref).max() < 1e-9 * np.abs(ref).max()
    c = rng.normal(size=blocks.z_cols.size)
    refT = lu.solve(c, trans="T")
    assert np.abs(blocks.solve_transposed(c) - refT).max() < 1e-9 * np.abs(refT).max()


@pytest.mark.parametrize("name", ["boom", pytest.param("rocking_slider_crank", marks=pytest.mark.slow)])   # 20 s
def test_both_solvers_reach_the_nested_optimum(name):
    """Measured, boom SMALL: nested 7.166661 kg at (78.665, 77.573) mm; condensed 4 iterations, Ipopt 7, both
    within 3e-10 of it in mass. Rocking slider-crank: nested 0.1745783 kg at (9.2018, 9.2839) mm in 6
    iterations; condensed 4 iterations (1e-10 in mass), Ipopt 14 (4.3e-8)."""
    build, formulation = CASES[name]
    problem = build()
    nested = get_method("nested")(problem, formulation, problem.design0, {"kkt_check": "false"}, Hooks())
    assert nested.success, nested.status
    for solver in ("condensed", "ipopt"):
        res = simultaneous_module.solve(problem, formulation, problem.design0, {**VM, "solver": solver}, Hooks())
        assert res.success, (solver, res.status)
        assert res.extra["solver"] == solver and res.extra["nlp_equality_violation"] < 1e-8
        assert res.mass_kg == pytest.approx(nested.mass_kg, rel=MASS_RTOL), solver
        assert np.abs(res.design / nested.design - 1).max() < 1e-4
        check = resimulate(problem, formulation, res.design)
        limit_mm = 1e3 * problem.formulation(formulation).limit
        assert check["max_mm"] == pytest.approx(limit_mm, rel=1e-6)
        assert res.arrays["lam"].shape == (len(res.arrays["t"]), problem.model.n_constraints)


def test_unsupported_combinations_are_refused_before_any_simulation(monkeypatch):
    problem = BOOM.build(**BOOM.SMALL)

    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(simultaneous_module, "simulator_for", no_simulation)
    with pytest.raises(InputError, match=r"solver 'fatrop'.*\['cylinder'\] are not linear"):
        simultaneous_module.solve(problem, "tip", problem.design0, {**VM, "solver": "fatrop"}, Hooks())
    with pytest.raises(InputError, match=r"free_drives.*not with the nonlinear joints \['cylinder'\]"):
        simultaneous_module.solve(problem, "tip", problem.design0,
                                  {**VM, "solver": "ipopt", "transcription.free_drives": "pivot O"}, Hooks())
    moving = BOOM.build(**{**BOOM.SMALL, "start": "reference"})
    with pytest.raises(InputError, match=r"start 'reference': the simultaneous transcription starts from static"):
        simultaneous_module.solve(moving, "tip", moving.design0, VM, Hooks())


def test_lagrangian_hessian_with_the_joint_terms_equals_central_differences(case):
    """The equilibrium rows' Hessian (element by element plus the joints' terms by AD) along a random
    direction against central differences of the Lagrangian gradient (step 1e-6): measured 1.8e-6 of 190
    (boom) and 2.4e-6 of 571 (slider-crank), the same with ``element_hessian=False``."""
    *_, tr, blocks, nlp = case
    rng = np.random.default_rng(3)
    w = tr.x0 + 0.01 * rng.normal(size=tr.x0.size)
    lam = rng.normal(size=tr.lbg.size)
    H = nlp.hessian(w, lam)                                    # both triangles (scipy CSR)
    grad_f = ca.Function("grad_f", [tr.nlp["x"]], [ca.gradient(tr.nlp["f"], tr.nlp["x"])])

    def grad(x):
        J = tr.jac_g(x, [])[1].sparse()
        return np.asarray(grad_f(x)).ravel() + J.T @ lam

    d, e = rng.normal(size=w.size), 1e-6
    fd = (grad(w + e * d) - grad(w - e * d)) / (2 * e)
    assert np.abs(H @ d - fd).max() < 1e-7 * np.abs(fd).max()


def test_cli_refuses_fatrop_with_a_cylinder_before_any_work(tmp_path, capsys):
    from casmbs.cli import main

    out = tmp_path / "out"
    rc = main(["solve", str(ROOT / "problems" / "luffing_boom.py"), "--formulation", "tip", "--method",
               "simultaneous", "--small", "--solver-option", "solver=fatrop", "--out", str(out)])
    text = capsys.readouterr()
    assert rc == 2
    assert "['cylinder'] are not linear" in text.err + text.out
    assert "warm start simulated" not in text.err + text.out
    assert not (out / "result.json").exists()
