"""The simulator's kernels in libraries by use (casmbs.dynamics.simulate_build, "Libraries by use"): the
simulation library alone when the one library is above the size limit, the derivative library built
when a derivative asks for it, and the one library of before (its cache key) when it fits.

A one-beam cantilever stands in for the spatial model (whose kernels take a minute or more to
compile): the size limit is set between the libraries' sizes, as the spatial robot's 11.4 MB of C
(one library) against its 4.3 MB simulation library lie on both sides of the limit. -O0: the same C,
compiled in seconds.
"""
from __future__ import annotations

import ctypes
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from conftest import empty_compile_cache

from casmbs import codegen
from casmbs.dynamics import chord_stepper, simulate_build
from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.fem.assembly import assemble

#: compiled and CasADi-VM values run the same operations (tests/test_codegen.py's VALUE_TOL)
VALUE_TOL = 1e-12
#: compiled derivatives come from jac_ga_step_G times the seeds, the VM's from its own AD of ga_step_G:
#: the same derivatives summed in another order (tests/test_codegen.py's DERIVATIVE_RTOL)
DERIVATIVE_RTOL = 1e-11
DESIGN = [0.05]     # m, the tube's outer diameter


def _source_bytes(functions, jacobian=None, extra: str = "") -> int:
    cg = ca.CodeGenerator("size_probe", {"with_header": False})
    for f in functions:
        cg.add(f)
        if jacobian is not None and f.name() == "ga_step_G":
            cg.add(jacobian)
    return len(cg.dump()) + len(extra)


def _has_symbol(library: str, name: str) -> bool:
    return hasattr(ctypes.CDLL(library), name)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One compile cache for the module, empty at its start, -O0."""
    yield from empty_compile_cache(tmp_path_factory, "-O0")


@pytest.fixture
def split_cache(cache, monkeypatch, cantilever):
    """The size limit between the libraries' sizes and the one library's; runs of 20 steps compile
    automatically (AUTO_COMPILE_MIN_STEPS)."""
    monkeypatch.setattr(simulate_build, "AUTO_COMPILE_MIN_STEPS", 20)
    system = assemble(cantilever(1))
    probe = Simulator(system, [0.0, 1e-3], start="reference", compile=False)
    G, jac_z = probe._kernels
    driver = chord_stepper.driver_source("ga_step_G", "ga_step_G_jac_z")
    sizes = {"simulation": _source_bytes([G, jac_z], extra=driver),
             "derivative": _source_bytes([G], probe.step_jacobian),
             "one": _source_bytes([G, jac_z], probe.step_jacobian, driver)}
    limit = max(sizes["simulation"], sizes["derivative"]) + 1000    # + the library's name in its C
    assert limit < sizes["one"], sizes
    monkeypatch.setattr(simulate_build, "AUTO_COMPILE_MAX_SOURCE_BYTES", limit)
    return system, sizes


def test_the_simulation_library_compiles_alone_by_default(split_cache):
    system, sizes = split_cache
    grid = uniform_grid(1e-3, 0.02)        # AUTO_COMPILE_MIN_STEPS steps: the automatic choice compiles
    assert len(grid) - 1 >= simulate_build.AUTO_COMPILE_MIN_STEPS
    sim = Simulator(system, grid, start="reference")
    info = sim.compile_info
    assert sim.compiled, info.message
    assert sizes["simulation"] <= info.source_bytes <= simulate_build.AUTO_COMPILE_MAX_SOURCE_BYTES   # + its name
    assert _has_symbol(info.library, chord_stepper.DRIVER_NAME)
    assert not _has_symbol(info.library, "jac_ga_step_G")      # the derivative kernel is not in it
    assert sim.derivative_compile_info is None
    fast = sim.run(DESIGN)
    assert fast.stats["stepper"] == "chord" and fast.stats["compiled"]
    vm = Simulator(system, grid, start="reference", compile=False).run(DESIGN)
    np.testing.assert_allclose(fast.q, vm.q, rtol=VALUE_TOL, atol=VALUE_TOL)
    # the Newton stepper's graph runs on the simulation library too: no derivative library for values
    newton = Simulator(system, grid, start="reference", stepper="newton").run(DESIGN)
    np.testing.assert_allclose(newton.q, vm.q, rtol=VALUE_TOL, atol=VALUE_TOL)
    assert sim.derivative_compile_info is None


def test_a_derivative_builds_the_derivative_library(split_cache):
    system, sizes = split_cache
    grid = uniform_grid(1e-3, 0.02)
    sims = {c: Simulator(system, grid, start="reference", compile=c) for c in (True, False)}
    sim = sims[True]
    assert sim.compiled and sim.derivative_compile_info is None
    jac = {c: np.asarray(ca.Function("dX", [d := ca.MX.sym("d")], [ca.jacobian(s.trajectory_function(d), d)])(DESIGN))
           for c, s in sims.items()}
    info = sim.derivative_compile_info
    assert info is not None and info.compiled and info.library != sim.compile_info.library, info.message
    assert sizes["derivative"] <= info.source_bytes <= simulate_build.AUTO_COMPILE_MAX_SOURCE_BYTES
    assert _has_symbol(info.library, "jac_ga_step_G")
    assert sim.step.name() == "ga_step"
    scale = np.abs(jac[False]).max()
    assert scale > 0
    np.testing.assert_allclose(jac[True], jac[False], rtol=0, atol=DERIVATIVE_RTOL * scale)
    # the derivative graph's values are the Newton graph's on the simulation library (the same C of ga_step_G)
    values = np.asarray(sim._trajectory_values(DESIGN))
    np.testing.assert_array_equal(np.asarray(sim.trajectory_function(DESIGN)), values)


def test_one_library_when_it_fits_with_the_key_of_before(cache, cantilever):
    libraries = set(cache.glob("*.so"))
    sim = Simulator(assemble(cantilever(1)), uniform_grid(1e-3, 0.02), start="reference", compile=True)
    assert sim.compiled and _has_symbol(sim.compile_info.library, "jac_ga_step_G")
    # the call of before (one library, the derivative kernel as ga_step_G's Jacobian) finds it in the cache
    before = codegen.compile_functions(sim._kernels, jacobian={"ga_step_G": sim.step_jacobian},
                                       extra_source=chord_stepper.driver_source("ga_step_G", "ga_step_G_jac_z"))
    assert before.cache_hit and before.library == sim.compile_info.library
    sim.step
    assert sim.derivative_compile_info is sim.compile_info        # no second library
    assert set(cache.glob("*.so")) - libraries == {Path(sim.compile_info.library)}


@pytest.mark.slow
def test_spatial_robot_simulation_library_compiles_alone(tmp_path, monkeypatch):
    """The spatial robot (SMALL): its one library (11.4 MB of C) is above the automatic limit, its simulation
    library (4.3 MB) within it and compiled alone; the chord run equals the CasADi VM's to round-off.
    -O0: about 10 s of compiler CPU (-Og: 26 s)."""
    from casmbs.design.problem import load_problem_module
    from casmbs.fem.assembly3d import assemble3d

    monkeypatch.setenv("CASMBS_CACHE", str(tmp_path))
    monkeypatch.setenv("CASMBS_CFLAGS", "-O0")
    monkeypatch.delenv("CASMBS_COMPILE", raising=False)
    mod = load_problem_module(str(Path(__file__).resolve().parents[1] / "problems" / "spatial_robot.py"))
    pb = mod.build(**mod.SMALL)
    system = assemble3d(pb.model)
    grid = pb.time_grid(pb.formulation("eq22").t_end)
    sim = Simulator(system, grid, pb.rho_inf, pb.start, compile=True)
    info = sim.compile_info
    assert sim.compiled and info.source_bytes <= simulate_build.AUTO_COMPILE_MAX_SOURCE_BYTES, info.message
    assert not _has_symbol(info.library, "jac_ga_step_G") and sim.derivative_compile_info is None
    fast = sim.run(pb.design0)
    assert fast.stats["stepper"] == "chord"
    vm = Simulator(system, grid, pb.rho_inf, pb.start, compile=False).run(pb.design0)
    np.testing.assert_allclose(fast.q, vm.q, rtol=0, atol=1e-10)     # chord vs Newton: the steps' tolerance
    newton = Simulator(system, grid, pb.rho_inf, pb.start, compile=True, stepper="newton").run(pb.design0)
    np.testing.assert_allclose(newton.q, vm.q, rtol=VALUE_TOL, atol=VALUE_TOL)


def test_spatial_robot_derivative_library_is_within_the_limit_and_holds_no_step_kernel():
    """The spatial robot's derivative library (``ga_step_G`` with ``jac_ga_step_G``, SMALL): its C within
    AUTO_COMPILE_MAX_SOURCE_BYTES (6.9 MB before, 4.2 MB after), so the automatic choice compiles it: the h column of
    ``jac_ga_step_G`` takes the residual from the residual kernel, and no step kernel ``(f_e, K_e)`` (2.7 MB) is
    in it. Nothing compiled: the C's size only."""
    from casmbs.design.problem import load_problem_module
    from casmbs.dynamics import genalpha, step_kernels
    from casmbs.fem.assembly3d import assemble3d

    mod = load_problem_module(str(Path(__file__).resolve().parents[1] / "problems" / "spatial_robot.py"))
    system = assemble3d(mod.build(**mod.SMALL).model)
    G, _, jac = step_kernels.step_kernels(system, genalpha.parameters(0.5))
    size = _source_bytes([G], jac)
    assert size <= simulate_build.AUTO_COMPILE_MAX_SOURCE_BYTES, size
    cg = ca.CodeGenerator("size_probe", {"with_header": False})
    cg.add(G)
    cg.add(jac)
    functions = set(re.findall(r"/\* (\w+):", cg.dump()))       # each generated function's comment
    assert {"beam3d_step_r", "beam3d_step_jac"} <= functions and "beam3d_step" not in functions, functions


@pytest.mark.slow
def test_spatial_robot_derivative_library_compiles_by_default(tmp_path, monkeypatch):
    """The spatial robot (SMALL) under the automatic choice: the first derivative builds its derivative library
    (4.2 MB of C, within the limit; 6.9 MB before, which left its derivatives in the CasADi VM), and the
    trajectory's design derivatives equal the VM's. -O0; SMALL's runs compile (AUTO_COMPILE_MIN_STEPS 0)."""
    from casmbs.design.problem import load_problem_module
    from casmbs.fem.assembly3d import assemble3d

    monkeypatch.setenv("CASMBS_CACHE", str(tmp_path))
    monkeypatch.setenv("CASMBS_CFLAGS", "-O0")
    monkeypatch.delenv("CASMBS_COMPILE", raising=False)
    monkeypatch.setattr(simulate_build, "AUTO_COMPILE_MIN_STEPS", 0)
    mod = load_problem_module(str(Path(__file__).resolve().parents[1] / "problems" / "spatial_robot.py"))
    pb = mod.build(**mod.SMALL)
    system = assemble3d(pb.model)
    grid = pb.time_grid(pb.formulation("eq22").t_end)
    sims = {c: Simulator(system, grid, pb.rho_inf, pb.start, compile=c) for c in (None, False)}
    assert sims[None].compiled and sims[None].derivative_compile_info is None, sims[None].compile_info.message
    d = ca.MX.sym("d", system.n_design)
    jac = {c: np.asarray(ca.Function("dX", [d], [ca.jacobian(s.trajectory_function(d), d)])(pb.design0))
           for c, s in sims.items()}
    info = sims[None].derivative_compile_info
    assert info.compiled and info.source_bytes <= simulate_build.AUTO_COMPILE_MAX_SOURCE_BYTES, info.message
    assert _has_symbol(info.library, "jac_ga_step_G")
    scale = np.abs(jac[False]).max()
    assert scale > 0
    np.testing.assert_allclose(jac[None], jac[False], rtol=0, atol=DERIVATIVE_RTOL * scale)
