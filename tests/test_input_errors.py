"""Bad input fails early with an InputError that names the item and the value, and the
CLI turns it into ``error: ...`` on stderr and exit status 2, before writing anything."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from casmbs.dynamics import genalpha
from casmbs.fem.assembly import assemble
from casmbs.cli import main
from casmbs.errors import InputError
from casmbs.dynamics.simulate import Simulator, uniform_grid

D = 0.05   # m


@pytest.fixture(scope="module")
def small_system(cantilever):
    return assemble(cantilever(2))


# -- library ------------------------------------------------------------------------------

def test_non_positive_diameter(cantilever, small_system, robot):
    model = cantilever(2)
    model.add_beam("extra", "N0", "N2", model.beams[0].section, diameter=-0.01)
    with pytest.raises(InputError, match=r"beam 'extra': outer diameter must be > 0 m, got -0\.01$"):
        assemble(model)
    sim = Simulator(small_system, [0.0, 1e-3])
    with pytest.raises(InputError, match=r"design 'd': outer diameter must be > 0 m, got -0\.004$"):
        sim.run([-0.004])
    pb = robot.build(**robot.SMALL)
    with pytest.raises(InputError, match=r"design 'd2': outer diameter must be > 0 m, got 0\.0$"):
        pb.check_design([0.04, 0.0, 0.03, 0.02])


def test_design_of_wrong_length(small_system, robot):
    pb = robot.build(**robot.SMALL)
    with pytest.raises(InputError, match=r"design: expected 4 values \(d1, d2, d3, d4\), got 3: \[0\.04, 0\.03, 0\.02\]"):
        pb.check_design([0.04, 0.03, 0.02])
    with pytest.raises(InputError, match=r"design: expected 1 values \(d\), got 2"):
        Simulator(small_system, [0.0, 1e-3]).run([D, D])


@pytest.mark.parametrize("rho_inf", [1.5, -0.1, float("nan"), "abc"])
def test_rho_inf_outside_0_1(small_system, rho_inf):
    with pytest.raises(InputError, match=rf"rho_inf: must be .*, got {rho_inf!r}"):
        genalpha.parameters(rho_inf)
    with pytest.raises(InputError, match=r"rho_inf"):
        Simulator(small_system, [0.0, 1e-3], rho_inf=rho_inf)


def test_rho_inf_option_of_the_problem(robot):
    with pytest.raises(InputError, match=r"option 'rho_inf': must be in \[0, 1\], got 1\.5"):
        robot.build(rho_inf=1.5)


@pytest.mark.parametrize("grid,message", [
    ([0.0, 0.1, 0.1, 0.2], r"time grid: must be strictly increasing, but t\[2\] = 0\.1 <= t\[1\] = 0\.1"),
    ([0.0, 0.2, 0.1], r"time grid: must be strictly increasing, but t\[2\] = 0\.1 <= t\[1\] = 0\.2"),
    ([0.0], r"time grid: needs at least 2 instants"),
])
def test_non_increasing_time_grid(small_system, grid, message):
    with pytest.raises(InputError, match=message):
        Simulator(small_system, grid)


def test_non_positive_time_step():
    with pytest.raises(InputError, match=r"h: time step must be > 0 s, got -0\.001"):
        uniform_grid(-1e-3, 1.0)


def test_unknown_option_name(robot, small_system):
    with pytest.raises(InputError, match=r"option 'foo': unknown \(known: .*rho_inf"):
        robot.build(foo=1)
    with pytest.raises(InputError, match=r"option 'hinge_a_drive': must be one of .*, got 'motor'"):
        robot.build(hinge_a_drive="motor")
    with pytest.raises(InputError, match=r"start: must be one of \('static', 'reference', 'rigid'\), got 'rest'"):
        Simulator(small_system, [0.0, 1e-3], start="rest")


# -- command line -------------------------------------------------------------------------

CLI_CASES = {
    "negative diameter": (["--design=-4,50,50,50"], ["--design 'd1'", "got -4 mm"]),
    "zero diameter": (["--design=50,0,50,50"], ["--design 'd2'", "got 0 mm"]),
    "design length": (["--design=40,30,20"], ["expected 4 values", "in mm, got 3"]),
    "rho_inf": (["--set", "rho_inf=1.5"], ["option 'rho_inf'", "got 1.5"]),
    "negative step": (["--set", "h=-5e-4"], ["option 'h'", "got -0.0005"]),
    "unknown option": (["--set", "foo=1"], ["option 'foo': unknown"]),
}


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_cli_bad_input_exits_2(robot_file, tmp_path, capsys, case):
    args, expected = CLI_CASES[case]
    out = tmp_path / "out"
    rc = main(["simulate", str(robot_file), *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ")
    for text in expected:
        assert text in err, f"{text!r} not in {err!r}"
    assert not out.exists(), "bad input must fail before anything is written"


@pytest.mark.parametrize("command", [["solve", "--formulation", "eq22", "--method", "nested"],
                                     ["solve", "--formulation", "eq22", "--method", "eqsl"]])
def test_cli_start_design_outside_the_bounds_exits_2(robot_file, tmp_path, capsys, command):
    out = tmp_path / "out"
    rc = main([command[0], str(robot_file), *command[1:], "--design=10,50,50,70", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "start design 'd1': 10 mm is outside its bounds [20, 60] mm" in err
    assert not out.exists()


def test_start_design_outside_the_bounds_is_named_by_every_method(robot):
    from casmbs.report.solve_job import Hooks
    from casmbs.methods import get_method

    pb = robot.build(**robot.SMALL)
    bad = pb.design0.copy()
    bad[3] = 0.07
    for method in ("nested", "nested-fd", "eqsl", "simultaneous"):
        with pytest.raises(InputError, match="start design 'd4': 70 mm is outside its bounds"):
            get_method(method)(pb, "eq22", bad, {}, Hooks())


def test_cli_exit_status_of_the_process(robot_file, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "casmbs.cli", "simulate", str(robot_file), "--set", "rho_inf=2",
                           "--out", "out"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "option 'rho_inf': must be in [0, 1], got 2.0" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_error_values_are_plain_numbers(small_system):
    """A numpy scalar must print as the number, not as np.float64(...)."""
    with pytest.raises(InputError) as info:
        Simulator(small_system, [0.0, 1e-3]).run(np.array([-0.004]))
    assert "np." not in str(info.value)


# -- a broken problem file ------------------------------------------------------------------

BROKEN_FILES = {
    "syntax error": ("PARAMS = {}\n\ndef build(**overrides)\n    return None\n", 3, "SyntaxError: expected ':'"),
    "error at import": ("PARAMS = {}\nSCALE = 1.0 / 0\n\ndef build(**overrides):\n    return None\n", 2,
                        "ZeroDivisionError: float division by zero"),
    "build raises": ("PARAMS = {}\n\n\ndef build(**overrides):\n    links = {'a': 1}\n    return links['b']\n", 6,
                     "KeyError: 'b'"),
}


@pytest.mark.parametrize("case", list(BROKEN_FILES))
def test_broken_problem_file_exits_2_with_its_line(tmp_path, capsys, case):
    text, line, error = BROKEN_FILES[case]
    path = tmp_path / "broken.py"
    path.write_text(text)
    out = tmp_path / "out"
    rc = main(["simulate", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == f"error: problem file '{path}': line {line}: {error}\n"
    assert not out.exists()
    rc = main(["--debug", "solve", str(path), "--formulation", "eq22", "--method", "nested", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback (most recent call last)" in err and err.endswith(f"line {line}: {error}\n")


# -- an output folder that cannot be created ---------------------------------------------------

@pytest.mark.parametrize("command", [["simulate", "ROBOT", "--small"],
                                     ["solve", "ROBOT", "--small", "--formulation", "eq22", "--method", "eqsl"],
                                     ["report", "--small"]])
def test_out_folder_that_cannot_be_created_exits_2(robot_file, tmp_path, capsys, command):
    args = [str(robot_file) if a == "ROBOT" else a for a in command]
    rc = main([*args, "--out", "/proc/casmbs/out"])
    err = capsys.readouterr()
    assert rc == 2
    assert err.err == "error: --out '/proc/casmbs/out': the folder cannot be created: No such file or directory\n"
    assert err.out == "", "nothing may run before the folder is checked"
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    rc = main([*args, "--out", str(blocker / "out")])
    assert rc == 2
    assert f"--out '{blocker / 'out'}': the folder cannot be created: Not a directory" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


# -- the careful Newton loop --------------------------------------------------------------------

def test_newton_step_converged_on_its_last_iteration_is_accepted(cantilever, monkeypatch):
    """A step that converges on iteration NEWTON_MAX_ITER is a converged step; one more needed is not."""
    from casmbs.dynamics import simulate

    sim = Simulator(assemble(cantilever(2, tip_mass=1.0, root_rotation=lambda t: 50 * t ** 2)),
                    uniform_grid(2e-3, 0.04))
    calls, res_jac = [], sim._res_jac

    def counting(z, *args):
        if not calls or calls[-1][0] is not args[0]:
            calls.append([args[0], 0])          # a new step (its previous q)
        calls[-1][1] += 1
        return res_jac(z, *args)

    sim._res_jac = counting
    ref = sim.run([D], careful=True)
    needed = max(n for _, n in calls)            # residual evaluations of the hardest step
    assert needed >= 3
    sim._res_jac = res_jac
    monkeypatch.setattr(simulate, "NEWTON_MAX_ITER", needed)
    np.testing.assert_array_equal(sim.run([D], careful=True).q, ref.q)
    monkeypatch.setattr(simulate, "NEWTON_MAX_ITER", needed - 1)
    with pytest.raises(simulate.StepConvergenceError, match=f"did not converge in {needed - 1} iterations"):
        sim.run([D], careful=True)


# -- the KKT check's nonnegative least squares ----------------------------------------------------

def test_nnls_on_nearly_dependent_columns_matches_enumeration():
    """Gradients of neighbouring instants are nearly dependent: the textbook active set cycled here
    (``nnls: no convergence in 66 iterations`` on this case before the guard)."""
    import itertools

    from casmbs.design.optimality import nnls_solve

    rng = np.random.default_rng(29)
    n = int(rng.integers(4, 13))
    A = rng.standard_normal((4, 3)) @ (np.abs(rng.standard_normal((3, n))) * rng.choice([1, -1], size=(1, n)))
    b = -np.abs(rng.standard_normal(4))
    x, info = nnls_solve(A, b)
    best = np.inf
    for k in range(n + 1):
        for S in itertools.combinations(range(n), k):
            xs = np.zeros(n)
            if S:
                xs[list(S)] = np.linalg.lstsq(A[:, S], b, rcond=None)[0]
            if np.all(xs >= 0):
                best = min(best, np.linalg.norm(A @ xs - b))
    assert info["converged"] and np.all(x >= 0)
    assert np.linalg.norm(A @ x - b) == pytest.approx(best, rel=1e-10)


# -- Ctrl-C during a solve ----------------------------------------------------------------------

ROBOT_TUBE_KG_PER_M2 = 2700.0 * 0.3 * np.pi / 4 * (1 - 0.8 ** 2)   # rho L pi/4 (1 - (1 - 2 wall)^2), per d^2


def _interrupt(args, out, wait_for, cwd):
    """Start ``casmbs`` with ``args``, send SIGINT once ``wait_for`` exists; (returncode, stdout, stderr)."""
    import os
    import signal
    import time
    from pathlib import Path

    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([sys.executable, "-m", "casmbs.cli", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.perf_counter()
    while not wait_for.exists() and proc.poll() is None and time.perf_counter() - t0 < 60:
        time.sleep(0.005)
    assert proc.poll() is None, f"finished before the interrupt: {proc.communicate()}"
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    return proc.returncode, stdout, stderr


@pytest.mark.parametrize("method", ["nested", "simultaneous"])
def test_interrupted_solve_keeps_its_last_iterate(robot_file, tmp_path, method):
    import json

    out = tmp_path / "out"
    rc, stdout, stderr = _interrupt(["solve", str(robot_file), "--small", "--formulation", "eq22", "--method", method,
                                     "--out", str(out)], out, out / "history.json", tmp_path)
    assert rc == 130, (stdout, stderr)
    assert "interrupted; result files written so far are kept" in stderr
    res = json.loads((out / "result.json").read_text())
    hist = json.loads((out / "history.json").read_text())["history"]
    assert res["status"] == "interrupted" and res["success"] is False
    assert hist and res["history"] == hist
    last = hist[-1]
    assert res["design_mm"] == last["design_mm"] and res["iterations"] == last["iteration"]
    d = np.array(res["design_si"])      # SI, exactly the design the trajectory was simulated for
    assert res["mass_kg"] == pytest.approx(ROBOT_TUBE_KG_PER_M2 * np.sum(d ** 2), rel=1e-12)
    # the re-simulated constraint of that design, by the careful stepper of this process
    from casmbs.design.problem import build_problem, load_problem_module
    from casmbs.report.solve_job import resimulate

    mod = load_problem_module(str(robot_file))
    check = resimulate(build_problem(mod, **mod.SMALL), "eq22", d)
    assert res["max_constraint_mm"] == pytest.approx(check["max_mm"], rel=1e-9)
    z = np.load(out / "trajectory.npz")
    np.testing.assert_array_equal(z["design"], d)
    assert not (out / "solution.npz").exists()


# -- a method whose design violates the dynamic constraint ------------------------------------------

FOUR_BAR = '''"""A small flexible four-bar (crank-rocker) written with the documented API; EQSL's Eq. (24) chain
(crank end, then the coupler's midpoint in the coupler's frame) ignores the closed loop."""
import math

import casadi as ca
import numpy as np

from casmbs.design.problem import Body, DesignProblem, Formulation, parse_overrides
from casmbs.fem.model import Model
from casmbs.fem.sections import Material, TubeSection

PARAMS = {"h": 2e-3, "t_end": 0.2, "output_dt": 0.02, "omega": 40.0, "T": 0.25, "limit": 1e-3, "d0": 0.04}


def angle(t, p):
    w, T = p["omega"], p["T"]
    return math.pi / 2 + w * (t ** 2 / (2 * T) + T / (4 * math.pi ** 2) * (ca.cos(2 * math.pi * t / T) - 1))


def rigid(t, p):
    a, b, c, g = 0.2, 0.8, 0.5, 0.8
    phi = angle(t, p)
    B = ca.vertcat(a * ca.cos(phi), a * ca.sin(phi))
    BD = ca.vertcat(g, 0.0) - B
    e = ca.norm_2(BD)
    th3 = ca.atan2(BD[1], BD[0]) + ca.acos((b ** 2 + e ** 2 - c ** 2) / (2 * b * e))
    return B, B + b * ca.vertcat(ca.cos(th3), ca.sin(th3))


def build(**overrides):
    p = parse_overrides(PARAMS, overrides)
    B, C = (np.asarray(ca.DM(ca.evalf(v))).ravel() for v in rigid(ca.DM(0.0), p))
    A, D = np.zeros(2), np.array([0.8, 0.0])
    steel, alu = TubeSection(Material(210e9, 0.3, 7850.0), 0.5), TubeSection(Material(72e9, 0.3, 2700.0), 0.1)
    model = Model(gravity=(0.0, -9.81))
    for k in range(4):
        model.add_design_variable(f"d{k + 1}")

    def member(name, P, Q, n, section, designs):
        ang = math.atan2(Q[1] - P[1], Q[0] - P[0])
        nodes = [f"{name}{i}" for i in range(n + 1)]
        for i, nd in enumerate(nodes):
            model.add_node(nd, *(P + (Q - P) * i / n), ang)
        for i in range(n):
            kw = {"diameter": 0.04} if designs is None else {"design": designs[i]}
            model.add_beam(f"{name}_e{i}", nodes[i], nodes[i + 1], section, **kw)
        return Body(name, tuple(nodes), tuple(f"{name}_e{i}" for i in range(n)))

    bodies = (member("AB", A, B, 1, steel, None), member("BC", B, C, 2, alu, ("d1", "d2")),
              member("DC", D, C, 2, alu, ("d3", "d4")))
    model.add_point_mass("m", "BC1", 0.5)
    model.pin_ground("AB0")
    model.prescribe_rotation("AB0", lambda t: angle(t, p))
    model.hinge("AB1", "BC0")
    model.pin_ground("DC0")
    model.hinge("BC2", "DC2")
    ic = model.node_dofs("BC1")

    def mid(t):
        Bt, Ct = rigid(t, p)
        return (Bt + Ct) / 2

    outputs = {"dx": lambda q, t: q[ic[0]] - mid(t)[0], "dy": lambda q, t: q[ic[1]] - mid(t)[1]}
    n = int(round(p["t_end"] / p["output_dt"]))
    form = Formulation("mid", "|deviation of the coupler midpoint| <= limit", p["t_end"],
                       tuple(round(k * p["output_dt"], 12) for k in range(n + 1)),
                       lambda q, t: ca.sqrt(outputs["dx"](q, t) ** 2 + outputs["dy"](q, t) ** 2), p["limit"],
                       ("dx", "dy"))
    return DesignProblem(
        name="four_bar_eqsl", model=model, h=p["h"], rho_inf=0.5, start="static", design0=np.full(4, p["d0"]),
        lower=np.full(4, 0.01), upper=np.full(4, 0.06), formulations={"mid": form}, outputs=outputs,
        bodies=bodies, params=p,
        eqsl_mapping={"dx": ("x", (("AB", "AB1"), ("BC", "BC1"))), "dy": ("y", (("AB", "AB1"), ("BC", "BC1")))})
'''


def test_eqsl_design_infeasible_on_the_dynamic_problem_exits_3(tmp_path, capsys):
    import json
    import re

    path = tmp_path / "four_bar_eqsl.py"
    path.write_text(FOUR_BAR)
    out = tmp_path / "eqsl"
    rc = main(["solve", str(path), "--formulation", "mid", "--method", "eqsl", "--solver-option", "eqsl_frame=body",
               "--solver-option", "feasible_end=off", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3
    res = json.loads((out / "result.json").read_text())
    assert res["success"] is False and res["status"] == "infeasible_on_dynamic_problem"
    assert res["method_status"] == "converged"          # EQSL's own verdict, kept
    mx = res["max_constraint_mm"]
    assert mx > 1.001
    m = re.search(r"the re-simulated maximum ([\d.]+) mm exceeds the limit 1 mm by ([\d.]+) mm \(([\d.]+) %\), more "
                  r"than the feasibility tolerance \(0\.1 %\); the method reported converged: Eq\. \(19\)", res["message"])
    assert m, res["message"]
    assert float(m.group(1)) == pytest.approx(mx, abs=1e-4)
    assert float(m.group(2)) == pytest.approx(mx - 1.0, rel=1e-3)
    assert float(m.group(3)) == pytest.approx(100 * (mx - 1.0), rel=1e-3)
    assert "error: solver status infeasible_on_dynamic_problem: the re-simulated maximum" in err
    assert "error" not in res["kkt"] and res["kkt"]["max_constraint_mm"] == pytest.approx(mx, rel=1e-6)
    # the same design simulated by `casmbs simulate` (fast path) shows the same violation
    sim_out = tmp_path / "sim"
    design = ",".join(f"{v:.12g}" for v in res["design_mm"])
    assert main(["simulate", str(path), "--design", design, "--out", str(sim_out)]) == 0
    summary = json.loads((sim_out / "summary.json").read_text())
    assert summary["max_constraint_mm"]["mid"] == pytest.approx(mx, rel=1e-6)
    # a tolerance that admits the violation restores the method's verdict; a bad one is an input error
    assert main(["solve", str(path), "--formulation", "mid", "--method", "eqsl", "--design", design,
                 "--solver-option", "feasibility_tol=abc", "--out", str(tmp_path / "bad")]) == 2
    assert "solver option 'feasibility_tol': expected a relative tolerance >= 0 (e.g. 1e-3), got 'abc'" in \
        capsys.readouterr().err


def test_feasibility_tolerance_boundary(small):
    from casmbs.report.solve_job import FEASIBILITY_TOL, feasibility

    assert FEASIBILITY_TOL == 1e-3
    assert feasibility(small, "eq22", 1.001, 1e-3)["feasible"]
    over = feasibility(small, "eq22", 1.0011, 1e-3)
    assert not over["feasible"] and over["excess_mm"] == pytest.approx(1.1e-3, rel=1e-9)
    assert feasibility(small, "eq22", 1.0011, 2e-3)["feasible"]


def test_interrupted_report_keeps_the_finished_cases_and_reuse_finishes(tmp_path):
    import json

    from casmbs.report.job import run_report

    out = tmp_path / "report"
    rc, stdout, stderr = _interrupt(["report", "--small", "--no-checks", "--methods", "eqsl,nested", "--out", str(out)],
                                    out, out / "eq22_nested" / "history.json", tmp_path)
    assert rc == 130, stderr
    assert "[eq22 / nested] interrupted; the finished cases are kept" in stdout
    done = json.loads((out / "eq22_eqsl" / "result.json").read_text())
    assert done["success"] is True and done["status"] == "converged"
    assert json.loads((out / "eq22_nested" / "result.json").read_text())["status"] == "interrupted"
    stamp = (out / "eq22_eqsl" / "result.json").stat().st_mtime_ns
    data = run_report(out, reuse=True, small=True, methods=["eqsl", "nested"], formulations=("eq22",), checks=False,
                      progress=lambda msg: None)
    assert data["notes"] == ["eq22 / nested: result file interrupted; re-solved."]
    assert (out / "eq22_eqsl" / "result.json").stat().st_mtime_ns == stamp
    assert data["results"]["eq22"]["nested"]["success"] is True


def test_interrupt_is_remembered_inside_the_block_only():
    """The first SIGINT is a request, acted upon at the job's check points; the second stops at once;
    neither outlives the job."""
    import os
    import signal
    import time

    from casmbs import interrupts

    before = signal.getsignal(signal.SIGINT)
    with interrupts.catch_interrupts():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)
        assert interrupts.requested()
        with pytest.raises(KeyboardInterrupt):
            interrupts.raise_if_requested()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
    assert not interrupts.requested() and signal.getsignal(signal.SIGINT) is before
    interrupts.raise_if_requested()               # no-op outside
