"""Compiled CasADi functions (casmbs.codegen) against the uncompiled ones, the fallback,
the disk cache, and the step convergence check of the fast path.

Compiling the SMALL robot's step kernels (0.9 MB of C, the same kernels as the
default mesh) takes 10-15 s on 2 cores, once for this module; the refined meshes
(n_sub = 2, 4) compile with -O0 in a few seconds each, as does everything else here.
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from conftest import empty_compile_cache

from casmbs import codegen
from casmbs.fem.assembly import assemble
from casmbs.errors import InputError, StepConvergenceError
from casmbs.design.responses import constraint_function
from casmbs.dynamics import genalpha, step_kernels
from casmbs.dynamics.simulate import AUTO_COMPILE_MAX_SOURCE_BYTES, STEP_CHECK_TOL, Simulator, uniform_grid

#: compiled and CasADi-VM values run the same floating-point operations in the same order
VALUE_TOL = 1e-12
#: derivatives of compiled kernels come from their Jacobian (jac_<name>) times the seeds,
#: CasADi's own from directional AD: same derivatives, summed in another order
#: (observed 1.5e-13 relative on SMALL), compared relative to the largest entry
DERIVATIVE_RTOL = 1e-11
DESIGN = np.array([45.40, 32.76, 37.99, 26.83]) * 1e-3    # m, paper Table 1 (EQSL)


def probe_function() -> ca.Function:
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0] * p[0]) + x[1] ** 2, ca.atan2(x[2], p[1]) * x[0], ca.sqrt(x[1] ** 2 + p[0] ** 2))
    return ca.Function("cg_probe", [x, p], [y], ["x", "p"], ["y"])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One compile cache for the module (CASMBS_CACHE), empty at its start."""
    yield from empty_compile_cache(tmp_path_factory)


def test_compiled_function_equals_casadi_and_second_build_hits_the_cache(tmp_path):
    f = probe_function()
    first = codegen.compile_functions([f], jacobian=["cg_probe"], cache_dir=tmp_path)
    assert first.compiled and not first.cache_hit, first.message
    g = first.functions["cg_probe"]
    assert g.is_a("External")
    rng = np.random.default_rng(0)
    x, p = rng.uniform(0.1, 1.0, 3), rng.uniform(0.1, 1.0, 2)
    np.testing.assert_allclose(np.asarray(g(x, p)), np.asarray(f(x, p)), rtol=VALUE_TOL, atol=0)
    # exact first derivatives through the compiled Jacobian, any number of directions
    sx, sp = rng.normal(size=(3, 3)), rng.normal(size=(2, 3))
    np.testing.assert_allclose(np.asarray(g.forward(3)(x, p, 0, sx, sp)), np.asarray(f.forward(3)(x, p, 0, sx, sp)),
                               rtol=DERIVATIVE_RTOL, atol=0)
    seed = rng.normal(size=(3, 5))
    for a, b in zip(g.reverse(5)(x, p, 0, seed), f.reverse(5)(x, p, 0, seed)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=DERIVATIVE_RTOL, atol=0)

    second = codegen.compile_functions([probe_function()], jacobian=["cg_probe"], cache_dir=tmp_path)
    assert second.compiled and second.cache_hit and second.library == first.library
    np.testing.assert_allclose(np.asarray(second.functions["cg_probe"](x, p)), np.asarray(f(x, p)),
                               rtol=VALUE_TOL, atol=0)
    name = first.library.split("/")[-1]
    assert sorted(q.name for q in tmp_path.iterdir()) == [name, name + ".sha256"]   # no temporary files left


def test_without_compiler_the_original_function_is_returned(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    f = probe_function()
    with caplog.at_level(logging.WARNING, logger="casmbs.codegen"):
        res = codegen.compile_functions([f], cache_dir=tmp_path)
        same = codegen.compiled(f, cache_dir=tmp_path)
    assert not res.compiled and res.functions["cg_probe"] is f and same is f
    assert "no working C compiler" in res.message
    assert any(r.levelno == logging.WARNING for r in caplog.records)
    assert list(tmp_path.iterdir()) == []


def test_failed_compilation_falls_back_with_a_warning(tmp_path, caplog):
    f = probe_function()
    with caplog.at_level(logging.WARNING, logger="casmbs.codegen"):
        res = codegen.compile_functions([f], cache_dir=tmp_path, flags=("-fno-such-option-casmbs",))
    assert not res.compiled and res.functions["cg_probe"] is f
    assert "compilation failed" in res.message
    assert any("compilation failed" in r.getMessage() for r in caplog.records)
    assert list(tmp_path.iterdir()) == []


def test_compile_option_and_environment_variable(monkeypatch, cantilever):
    for raw, expected in (("1", True), ("on", True), ("0", False), ("false", False), ("", None)):
        monkeypatch.setenv("CASMBS_COMPILE", raw)
        assert codegen.env_compile_option() is expected
    monkeypatch.setenv("CASMBS_COMPILE", "maybe")
    with pytest.raises(InputError, match="CASMBS_COMPILE.*'maybe'"):
        codegen.env_compile_option()
    monkeypatch.setenv("CASMBS_COMPILE", "0")
    system = assemble(cantilever(1))
    assert not Simulator(system, [0.0, 1e-3], start="reference").compiled
    with pytest.raises(InputError, match="compile.*'yes'"):
        Simulator(system, [0.0, 1e-3], start="reference", compile="yes")


# -- the simulator's step kernels -------------------------------------------
@pytest.fixture(scope="module")
def small_robot(robot, cache):
    """SMALL robot (eq22 horizon): its problem and a simulator compiled and one not."""
    pb = robot.build(**robot.SMALL)
    system = assemble(pb.model)
    grid = pb.time_grid(pb.formulation("eq22").t_end)
    sims = {c: Simulator(system, grid, pb.rho_inf, pb.start, compile=c) for c in (False, True)}
    assert sims[True].compiled, f"the tests need a C compiler: {sims[True].compile_info.message}"
    return pb, system, grid, sims


def test_small_robot_compiled_run_equals_uncompiled(small_robot):
    pb, system, grid, sims = small_robot
    X = {c: np.asarray(sim.trajectory_function(DESIGN)) for c, sim in sims.items()}
    np.testing.assert_allclose(X[True], X[False], rtol=VALUE_TOL, atol=VALUE_TOL)
    traj = sims[True].run(DESIGN)
    assert traj.stats["path"] == "fast" and traj.stats["compiled"]
    assert traj.stats["compile_time_s"] > 0 and traj.stats["build_time_s"] > 0
    np.testing.assert_allclose(traj.q, sims[False].run(DESIGN).q, rtol=VALUE_TOL, atol=VALUE_TOL)


def test_small_robot_second_simulator_loads_from_the_cache(small_robot):
    pb, system, grid, sims = small_robot
    again = Simulator(system, grid, pb.rho_inf, pb.start, compile=True)
    assert again.compiled and again.compile_info.cache_hit
    assert again.compile_info.library == sims[True].compile_info.library
    assert again.compile_time_s < sims[True].compile_time_s


def test_small_robot_constraint_derivatives_equal_uncompiled(small_robot):
    pb, system, grid, sims = small_robot
    c = {k: constraint_function(pb, "eq22", sim) for k, sim in sims.items()}
    np.testing.assert_allclose(np.asarray(c[True](DESIGN)), np.asarray(c[False](DESIGN)), rtol=VALUE_TOL, atol=0)
    fwd = {k: np.asarray(f.forward(4)(DESIGN, 0, np.eye(4))) for k, f in c.items()}     # 4 directions
    nc = c[False].size1_out(0)
    rev = {k: np.asarray(f.reverse(nc)(DESIGN, 0, np.eye(nc))).T for k, f in c.items()}   # one seed per instant
    scale = np.abs(fwd[False]).max()
    assert scale > 0
    np.testing.assert_allclose(fwd[True], fwd[False], rtol=0, atol=DERIVATIVE_RTOL * scale)
    np.testing.assert_allclose(rev[True], rev[False], rtol=0, atol=DERIVATIVE_RTOL * scale)
    np.testing.assert_allclose(rev[False], fwd[False], rtol=0, atol=DERIVATIVE_RTOL * scale)


# -- automatic mode and the convergence check (one-beam cantilever, compiles in seconds)
def test_automatic_mode_uses_the_cache_for_short_runs(cantilever, tmp_path, monkeypatch):
    monkeypatch.setenv("CASMBS_CACHE", str(tmp_path))
    monkeypatch.delenv("CASMBS_COMPILE", raising=False)
    system = assemble(cantilever(1))
    short = uniform_grid(1e-3, 0.01)
    first = Simulator(system, short, start="reference")
    assert not first.compiled and "not in the compile cache" in first.compile_info.message
    forced = Simulator(system, short, start="reference", compile=True)
    assert forced.compiled and not forced.compile_info.cache_hit
    auto = Simulator(system, short, start="reference")
    assert auto.compiled and auto.compile_info.cache_hit
    d = [0.05]
    np.testing.assert_allclose(auto.run(d).q, first.run(d).q, rtol=VALUE_TOL, atol=VALUE_TOL)


def test_simulator_without_compiler_runs_uncompiled(cantilever, cache, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    sim = Simulator(assemble(cantilever(1)), uniform_grid(1e-3, 0.01), start="reference", compile=True)
    assert not sim.compiled
    traj = sim.run([0.05])
    assert traj.stats["path"] == "fast" and not traj.stats["compiled"]


@pytest.mark.parametrize("compile_kernels", [False, True])
def test_non_converged_step_is_never_returned(cantilever, cache, compile_kernels):
    # h = 5 s on a 0.6 m beam (first period ~ 5 ms): Newton stalls at the first step,
    # scaled residual ~6e-8 after 25 iterations (careful stepper)
    h = 5.0
    sim = Simulator(assemble(cantilever(1)), uniform_grid(h, 4 * h), start="reference", compile=compile_kernels)
    assert sim.compiled is compile_kernels
    X = np.asarray(sim.trajectory_function([0.05]))
    assert np.all(np.isfinite(X[:, 0]))
    assert np.all(np.isnan(X[:, 1:]))              # from the failed step on, no result
    with pytest.raises(StepConvergenceError, match=r"t = 5 s") as err:
        sim.run([0.05])
    assert err.value.t == pytest.approx(h, abs=0)
    assert err.value.residual > STEP_CHECK_TOL


# -- refined meshes: the step kernels come from one element kernel (casmbs.dynamics.step_kernels)
def _kernel_source_bytes(system) -> int:
    G, jac_z, jac_G = step_kernels.step_kernels(system, genalpha.parameters(0.5))
    cg = ca.CodeGenerator("size_probe", {"with_header": False})
    for f in (G, jac_z, jac_G):
        cg.add(f)
    return len(cg.dump())


def test_step_kernel_code_does_not_grow_with_the_mesh(robot):
    size = {ns: _kernel_source_bytes(assemble(robot.build(**{**robot.SMALL, "n_sub": ns}).model)) for ns in (1, 4)}
    # 4 beams -> 16 beams: only the constant scatter data grow (observed 0.86 -> 0.95 MB)
    assert size[4] < 1.25 * size[1], size
    assert size[4] < AUTO_COMPILE_MAX_SOURCE_BYTES / 2, size


def test_step_kernels_equal_the_expanded_residual_and_its_jacobians(robot):
    system = assemble(robot.build(**{**robot.SMALL, "n_sub": 2}).model)
    p = genalpha.parameters(0.5)
    G, jac_z, jac_G = step_kernels.step_kernels(system, p)
    n, m = system.n_dof, system.n_con
    rng = np.random.default_rng(3)
    z = np.concatenate([system.q_ref + 1e-3 * rng.normal(size=n), 1e-6 * rng.normal(size=m)])
    par = np.concatenate([system.q_ref, 0.1 * rng.normal(size=3 * n), [0.01, 2e-3], DESIGN])
    zs, ps = ca.SX.sym("z", n + m), ca.SX.sym("par", par.size)
    split = ca.vertsplit(ps, [0, n, 2 * n, 3 * n, 4 * n, 4 * n + 1, 4 * n + 2, par.size])
    R = genalpha.step_residual(system, p)(zs[:n], zs[n:], *split)     # one expanded SX graph
    ref = ca.Function("ref", [zs, ps], [R, ca.jacobian(R, zs), ca.jacobian(R, ps)])(z, par)
    ref = [np.asarray(a) for a in ref]
    J, R1 = (np.asarray(a) for a in jac_z(z, par))
    Jz, Jp = (np.asarray(a) for a in jac_G(z, par, 0))
    for got, want in ((np.asarray(G(z, par)), ref[0]), (R1, ref[0]), (J, ref[1]), (Jz, ref[1]), (Jp, ref[2])):
        np.testing.assert_allclose(got, want, rtol=0, atol=VALUE_TOL * np.abs(want).max())


@pytest.mark.parametrize("n_sub", [2, 4])
def test_refined_robot_compiles_and_equals_uncompiled(robot, cache, monkeypatch, n_sub):
    monkeypatch.setenv("CASMBS_CFLAGS", "-O0")     # compiles in seconds; the same C as with -Og
    pb = robot.build(**{**robot.SMALL, "n_sub": n_sub})
    system = assemble(pb.model)
    grid = pb.time_grid(pb.formulation("eq22").t_end)
    sims = {c: Simulator(system, grid, pb.rho_inf, pb.start, compile=c) for c in (False, True)}
    info = sims[True].compile_info
    assert sims[True].compiled and info.functions["ga_step_G_jac_z"].is_a("External"), info.message
    assert not info.cache_hit and info.source_bytes < AUTO_COMPILE_MAX_SOURCE_BYTES
    fast = sims[True].run(DESIGN)
    assert fast.stats["path"] == "fast" and fast.stats["compiled"]
    np.testing.assert_allclose(fast.q, sims[False].run(DESIGN).q, rtol=VALUE_TOL, atol=VALUE_TOL)
    np.testing.assert_allclose(sims[True].run(DESIGN, careful=True).q, fast.q, rtol=0, atol=1e-10)
    auto = Simulator(system, grid, pb.rho_inf, pb.start)       # automatic mode finds the library
    assert auto.compiled and auto.compile_info.cache_hit


@pytest.mark.parametrize("coordinates", ["reduced", "full"])
def test_element_mapped_sensitivity_kernels_equal_the_expanded_ones(small, monkeypatch, coordinates):
    from casmbs.design import sensitivities as sens
    sim = Simulator(assemble(small.model), small.time_grid(small.formulation("eq22").t_end), small.rho_inf,
                    small.start, compile=False)
    X = sim.trajectory_function(DESIGN)
    J = {}
    for kind, limit in (("sx", 10**9), ("mx", 0)):
        monkeypatch.setattr(sens, "SX_KERNEL_MAX_INSTRUCTIONS", limit)
        J[kind] = np.asarray(sens.direct_sensitivity_function(small, "eq22", sim, coordinates)(X, DESIGN))
    scale = np.abs(J["sx"]).max()
    assert scale > 0
    np.testing.assert_allclose(J["mx"], J["sx"], rtol=0, atol=DERIVATIVE_RTOL * scale)


def test_compiler_timeout_kills_the_whole_process_group(tmp_path):
    """A compiler that outlives the timeout is killed with its children (``cc`` runs ``cc1`` as a child:
    killing ``cc`` alone left ``cc1`` running, reparented to init)."""
    import os
    import subprocess
    import time
    from casmbs.codegen import run_compiler
    child_pid = tmp_path / "child.pid"
    fake = tmp_path / "fake_cc"
    fake.write_text(f"#!/bin/sh\nsleep 60 &\necho $! > {child_pid}\nwait\n")
    fake.chmod(0o755)
    with pytest.raises(subprocess.TimeoutExpired):
        run_compiler([str(fake)], timeout=1.0)
    pid = int(child_pid.read_text())
    for _ in range(50):                 # SIGKILL delivered; the orphan is reaped by init
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(pid, 9)
        pytest.fail(f"the compiler's child {pid} outlived the timeout")
    out = run_compiler(["/bin/sh", "-c", "echo ok; exit 3"], timeout=30.0)
    assert (out.returncode, out.stdout) == (3, "ok\n")
