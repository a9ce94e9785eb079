"""Issue 23: inputs, interrupts, folder locking and noise, as a careful user and a batch scheduler meet them.

Every bad input is an ``error: ...`` naming the item and the value, exit status 2, before any work
(nothing written, no build); SIGTERM is handled like SIGINT (exit 143, the interrupted result);
one ``--out`` folder holds one run at a time; the files a run leaves are its own; no qpOASES banner.
All on tests/tiny_tube.py (a nested solve of it takes about a second).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from casmbs.cli import main
from casmbs.design.problem import build_problem, load_problem_module

ROOT = Path(__file__).resolve().parents[1]
TINY = Path(__file__).resolve().parent / "tiny_tube.py"
SOLVE = ["solve", str(TINY), "--formulation", "radial", "--method", "nested"]


@pytest.fixture(scope="module")
def tiny():
    mod = load_problem_module(str(TINY))
    return mod, build_problem(mod)


def _run(args, capsys):
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# -- item 4: sweep units against the parameter's declared unit ------------------------------------

def test_declared_units_are_read_from_the_params_comments():
    from casmbs.study.units import declared_units

    units = declared_units(TINY)
    assert units == {"length": "m", "omega": "rad/s", "T": "s", "h": "s", "t_end": "s", "limit": "m"}
    robot = declared_units(ROOT / "problems" / "robot_2dof.py")
    assert robot["theta1_0_deg"] == "deg" and robot["E"] == "Pa" and "wall_ratio" not in robot


@pytest.mark.parametrize("item, words", [
    ("limit=1kg:2kg:3", ["'kg' is a unit of mass", "'limit' is a length (declared in m)"]),
    ("limit=1mm:2s:3", ["mixed units (mm and s)"]),
    ("limit=1mm:0.002:3", ["mixed units (mm and none)"]),
    ("rho_inf=0.1s:0.2s:2", ["'rho_inf' declares no unit"]),
])
def test_sweep_unit_of_another_quantity_or_mixed_exits_2(tmp_path, capsys, item, words):
    out = tmp_path / "study"
    rc, stdout, err = _run(["study", str(TINY), "--formulation", "radial", "--method", "nested", "--sweep", item,
                            "--out", str(out)], capsys)
    assert rc == 2, err
    assert err.startswith(f"error: --sweep {item!r}: ")
    for w in words:
        assert w in err
    assert stdout == "" and not out.exists()


def test_sweep_units_convert_to_the_declared_unit(tiny):
    from casmbs.study.cases import parse_sweep
    from casmbs.study.units import declared_units

    mod, _ = tiny
    units = declared_units(TINY)
    assert parse_sweep("limit=0.5mm:2mm:4", mod.PARAMS, units) == ("limit", pytest.approx([5e-4, 1e-3, 1.5e-3, 2e-3]))
    assert parse_sweep("T=40ms:60ms:3", mod.PARAMS, units) == ("T", pytest.approx([0.04, 0.05, 0.06]))
    assert parse_sweep("limit=0.001:0.002:2", mod.PARAMS, units) == ("limit", [0.001, 0.002])
    robot = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    deg = parse_sweep("theta1_0_deg=1rad:2rad:2", robot.PARAMS, declared_units(robot.__file__))[1]
    assert deg == pytest.approx([180 / np.pi, 360 / np.pi], rel=1e-15)


# -- item 7: SIGTERM like SIGINT -------------------------------------------------------------------

def _signal_run(args, wait_for, signals, cwd, gap_s=0.0):
    """Start ``casmbs args``; once ``wait_for`` exists send ``signals`` ``gap_s`` apart; (rc, stdout, stderr)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "casmbs.cli", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.perf_counter()
    while not wait_for.exists() and proc.poll() is None and time.perf_counter() - t0 < 60:
        time.sleep(0.002)
    assert proc.poll() is None, f"finished before the signal: {proc.communicate()}"
    for k, sig in enumerate(signals):
        if k:
            time.sleep(gap_s)
        proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    return proc.returncode, stdout, stderr


#: a solve long enough (seconds) to be signalled mid-run: the robot's SMALL variant, nested
ROBOT_SOLVE = ["solve", str(ROOT / "problems" / "robot_2dof.py"), "--small", "--formulation", "eq22", "--method",
               "nested"]


def test_sigterm_during_a_solve_exits_143_with_the_interrupted_result(tmp_path):
    out = tmp_path / "out"
    rc, stdout, stderr = _signal_run([*ROBOT_SOLVE, "--out", str(out)], out / "history.json", [signal.SIGTERM],
                                     tmp_path)
    assert rc == 143, (stdout, stderr)
    assert "stopped by SIGTERM; result files written so far are kept" in stderr
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "interrupted" and res["success"] is False
    assert res["message"].startswith("interrupted by SIGTERM")
    hist = json.loads((out / "history.json").read_text())
    assert hist["partial"] is True and res["history"] == hist["history"]
    assert res["design_si"] == hist["history"][-1]["design_si"]


def test_sigterm_during_a_simulation_exits_143(tmp_path):
    out = tmp_path / "sim"
    rc, stdout, stderr = _signal_run(["simulate", str(TINY), "--out", str(out)], out, [signal.SIGTERM], tmp_path)
    assert rc == 143, (stdout, stderr)
    assert "Traceback" not in stderr


def test_sigterm_during_a_report_exits_143_keeping_the_interrupted_case(tmp_path):
    out = tmp_path / "report"
    rc, stdout, stderr = _signal_run(["report", "--small", "--methods", "nested", "--no-checks", "--out", str(out)],
                                     out / "eq22_nested" / "history.json", [signal.SIGTERM], tmp_path)
    assert rc == 143, (stdout, stderr)
    res = json.loads((out / "eq22_nested" / "result.json").read_text())
    assert res["status"] == "interrupted" and res["message"].startswith("interrupted by SIGTERM")


def test_sigterm_during_a_study_exits_143_keeping_its_table(tmp_path):
    out = tmp_path / "study"
    rc, stdout, stderr = _signal_run(["study", str(TINY), "--formulation", "radial", "--method", "nested", "--starts",
                                      "2", "--workers", "1", "--out", str(out)], out / "study.parquet",
                                     [signal.SIGTERM], tmp_path)
    assert rc == 143, (stdout, stderr)
    assert "stopped by SIGTERM" in stderr and "Traceback" not in stderr
    assert (out / "study.parquet").is_file()


def test_two_sigints_20_ms_apart_still_write_the_result(tmp_path):
    out = tmp_path / "out"
    rc, stdout, stderr = _signal_run([*ROBOT_SOLVE, "--out", str(out)], out / "history.json",
                                     [signal.SIGINT, signal.SIGINT], tmp_path, gap_s=0.02)
    assert rc == 130, (stdout, stderr)
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "interrupted"


def test_a_second_signal_while_the_interrupted_result_is_written_cannot_cut_it_short(tiny, tmp_path, monkeypatch):
    """Deterministic form of the 20 ms window: the second SIGINT arrives inside write_interrupted, where it
    used to escape before the re-simulation's ``try`` (no result.json)."""
    import casmbs.fem.assembly as assembly
    import casmbs.methods as methods
    import casmbs.methods.eqsl  # noqa: F401 - imported now, so that it binds the real assemble
    from casmbs.report.solve_job import run_solve_job

    _, problem = tiny
    d0 = problem.design0

    def fake_solve(problem, formulation, design0, options, hooks):
        entry = {"iteration": 0, "mass_kg": 0.5, "design_si": list(d0), "design_mm": list(1e3 * d0),
                 "dynamic_simulations": 1}
        hooks.record(entry)
        os.kill(os.getpid(), signal.SIGINT)                 # the first: remembered
        hooks.record(dict(entry, iteration=1))              # acted on here
        raise AssertionError("not interrupted")

    real, sent = assembly.assemble, []

    def assemble_and_interrupt_again(model):
        if not sent:                                        # once: a module imported meanwhile may keep this one
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)             # the second, 20 ms later
            time.sleep(0.02)
        return real(model)

    monkeypatch.setattr(methods, "get_method", lambda name: fake_solve)
    monkeypatch.setattr(assembly, "assemble", assemble_and_interrupt_again)
    with pytest.raises(KeyboardInterrupt):
        run_solve_job(problem, "radial", "eqsl", d0, {}, tmp_path, progress=lambda m: None, kkt=False)
    res = json.loads((tmp_path / "result.json").read_text())
    assert res["status"] == "interrupted" and res["iterations"] == 1
    assert res["resimulation_error"] == "the run was interrupted again before the re-simulation"
    assert sent == [True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# -- item 8: one run per folder; the files are the run's own ----------------------------------------

def test_a_second_run_into_a_held_folder_exits_2_naming_the_holder(tmp_path, capsys):
    from casmbs.results import LOCK_FILE, folder_lock

    out = tmp_path / "out"
    with folder_lock(out, "casmbs solve other.py --out out"):
        rc, stdout, err = _run([*SOLVE, "--out", str(out)], capsys)
        assert rc == 2
        assert err == (f"error: --out {str(out)!r}: in use by another casmbs run (pid {os.getpid()}: casmbs solve "
                       f"other.py --out out); wait for it to end or choose another folder\n")
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]
    assert not out.exists(), "the lock removes the folder it created and the run left empty"
    rc, _, err = _run([*SOLVE, "--out", str(out)], capsys)
    assert rc == 0, err
    assert (out / "result.json").is_file() and not (out / LOCK_FILE).exists()


def test_concurrent_solves_into_one_folder_one_exits_2(tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "casmbs.cli", *ROBOT_SOLVE, "--out", str(out)]
    first = subprocess.Popen(cmd, cwd=tmp_path, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.perf_counter()
    while not (out / "history.json").exists() and first.poll() is None and time.perf_counter() - t0 < 60:
        time.sleep(0.002)
    second = subprocess.run(cmd, cwd=tmp_path, env=env, text=True, capture_output=True, timeout=120)
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert second.returncode == 2, second.stderr
    assert f"in use by another casmbs run (pid {first.pid}: casmbs solve" in second.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["history"] == json.loads((out / "history.json").read_text())["history"]


def test_files_of_an_earlier_run_are_cleared_and_history_is_final(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "solution.npz").write_bytes(b"stale")
    (out / "history.json").write_text('{"partial": true, "history": [{"iteration": 99}]}')
    (out / "notes.txt").write_text("the user's own")
    rc, _, err = _run([*SOLVE, "--out", str(out)], capsys)
    assert rc == 0, err
    assert not (out / "solution.npz").exists(), "nested writes no solution.npz: the stale one must go"
    hist = json.loads((out / "history.json").read_text())
    assert hist["partial"] is False
    assert hist["history"] == json.loads((out / "result.json").read_text())["history"]
    assert (out / "notes.txt").read_text() == "the user's own"


@pytest.fixture(scope="module")
def solved_case(tmp_path_factory):
    case = tmp_path_factory.mktemp("reuse") / "radial_nested"
    assert main([*SOLVE, "--out", str(case)]) == 0
    return case


@pytest.mark.parametrize("edit, reason", [
    (lambda text, d: b"\xff\xfe" + text.encode(), "corrupt (UnicodeDecodeError)"),
    (lambda text, d: "null", "corrupt (a JSON NoneType, not an object)"),
    (lambda text, d: json.dumps(dict(d, iterations="4")), "corrupt (wrong type of iterations)"),
    (lambda text, d: json.dumps(dict(d, success="yes", history={})), "corrupt (wrong type of success, history)"),
    (lambda text, d: json.dumps(dict(d, problem=None)), "corrupt (wrong type of problem)"),
    (lambda text, d: json.dumps(dict(d, design_si=[0.01])), "corrupt (a design that is not one finite value"),
    (lambda text, d: json.dumps(dict(d, mass_kg=0.001)), "inconsistent (mass_kg 0.001 kg, but its design weighs"),
])
def test_reuse_refuses_a_corrupt_or_edited_result(tiny, solved_case, tmp_path, edit, reason):
    import shutil

    from casmbs.report.job import valid_result

    _, problem = tiny
    case = tmp_path / "case"
    shutil.copytree(solved_case, case)
    path = case / "result.json"
    assert valid_result(path, problem, "radial", "nested") == (True, "valid")
    text = path.read_text()
    new = edit(text, json.loads(text))
    path.write_bytes(new if isinstance(new, bytes) else new.encode())
    ok, why = valid_result(path, problem, "radial", "nested")
    assert not ok and why.startswith(reason), why


# -- items 9, 10: clear exit-2 messages before any work ------------------------------------------------

BUILD_42 = "PARAMS = {}\n\n\ndef build(**overrides):\n    return 42\n"
BUILD_RAISES = "PARAMS = {}\n\n\ndef build(**overrides):\n    links = {'a': 1}\n    return links['b']\n"


@pytest.mark.parametrize("command", [["simulate"], ["solve", "--formulation", "f", "--method", "nested"],
                                     ["study", "--formulation", "f", "--method", "nested"], ["report"]])
def test_build_returning_the_wrong_type_exits_2(tmp_path, capsys, command):
    path = tmp_path / "p42.py"
    path.write_text(BUILD_42)
    args = [command[0], *(["--problem", str(path)] if command[0] == "report" else [str(path)]), *command[1:]]
    out = tmp_path / "out"
    rc, stdout, err = _run([*args, "--out", str(out)], capsys)
    assert rc == 2
    assert err == f"error: problem file {str(path)!r}: build() returned int 42, expected a casmbs DesignProblem\n"
    assert not out.exists()


def test_study_whose_build_raises_exits_2_with_its_line(tmp_path, capsys):
    path = tmp_path / "raises.py"
    path.write_text(BUILD_RAISES)
    rc, _, err = _run(["study", str(path), "--formulation", "f", "--method", "nested", "--out", str(tmp_path / "o")],
                      capsys)
    assert rc == 2
    assert err == f"error: problem file {str(path)!r}: line 6: KeyError: 'b'\n"


def _tiny_copy(tmp_path, name):
    path = tmp_path / name
    path.write_text(TINY.read_text())
    return path


BAD_INPUTS = {
    "problem file without .py": (lambda t: ["simulate", str(_tiny_copy(t, "tiny.txt"))],
                                 "problem file '{tmp}/tiny.txt': expected a Python file whose name ends in .py"),
    "set h=inf": (lambda t: ["simulate", str(TINY), "--set", "h=inf"],
                  "option 'h': must be a finite number, got 'inf'"),
    "set limit=nan": (lambda t: ["solve", str(TINY), "--formulation", "radial", "--method", "eqsl", "--set",
                                 "limit=nan"], "option 'limit': must be a finite number, got 'nan'"),
    "magnification nan": (lambda t: ["simulate", str(TINY), "--magnification", "nan"],
                          "--magnification: must be a finite number > 0, got nan"),
    "solver option without =": (lambda t: [*SOLVE, "--solver-option", "max_iter"],
                                "--solver-option 'max_iter': expected name=value"),
    "ipopt option type": (lambda t: ["solve", str(TINY), "--formulation", "radial", "--method", "simultaneous-ipopt",
                                     "--solver-option", "max_iter=abc"],
                          "solver option 'max_iter': Ipopt refuses 'abc': expected an integer"),
    "ipopt option name": (lambda t: [*SOLVE, "--solver-option", "driver=ipopt", "--solver-option", "max_itr=5"],
                          "solver option 'max_itr': unknown (neither the method's nor Ipopt's)"),
    "ipopt option value": (lambda t: [*SOLVE, "--solver-option", "driver=ipopt", "--solver-option",
                                      "mu_strategy=fast"],
                           "solver option 'mu_strategy': Ipopt refuses 'fast': Setting: \"fast\" is not a valid "
                           "setting for Option: mu_strategy"),
    "out empty": (lambda t: [*SOLVE[:1], str(TINY), *SOLVE[2:], "--out", ""], "--out '': expected a folder name"),
    "report methods": (lambda t: ["report", "--methods", "nested,foo"],
                       "--methods 'nested,foo': unknown 'foo' (known: eqsl, simultaneous"),
    "study seed": (lambda t: ["study", str(TINY), "--formulation", "radial", "--method", "nested", "--seed", "-5"],
                   "--seed: must be an integer >= 0, got -5"),
    "study scheduler": (lambda t: ["study", str(TINY), "--formulation", "radial", "--method", "nested",
                                   "--scheduler", "tcp:/host:8786"],
                        "--scheduler 'tcp:/host:8786': expected a Dask scheduler address scheme://host:port"),
    "study scheduler port": (lambda t: ["study", str(TINY), "--formulation", "radial", "--method", "nested",
                                        "--scheduler", "tcp://host:99999"], "--scheduler 'tcp://host:99999'"),
    "study out is a file": (lambda t: ["study", str(TINY), "--formulation", "radial", "--method", "nested",
                                       "--out", str(TINY)], f"--out {str(TINY)!r}: exists and is not a folder"),
    "study out cannot be created": (lambda t: ["study", str(TINY), "--formulation", "radial", "--method", "nested",
                                               "--out", "/proc/casmbs/out"],
                                    "--out '/proc/casmbs/out': the folder cannot be created"),
    "study solver option": (lambda t: ["study", str(TINY), "--formulation", "radial", "--method", "eqsl,nested",
                                       "--solver-option", "max_iter=50", "--solver-option", "bogus=1"],
                            "option 'bogus': unknown"),
    "check-gradients tol nan": (lambda t: ["check-gradients", str(TINY), "--formulation", "radial", "--tol", "nan"],
                                "--tol: must be a finite number > 0, got nan"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exits_2_before_any_work(tmp_path, capsys, case):
    make, expected = BAD_INPUTS[case]
    args = make(tmp_path)
    out = tmp_path / "out"
    if "--out" not in args and args[0] != "check-gradients":
        args += ["--out", str(out)]
    t0 = time.perf_counter()
    rc, stdout, err = _run(args, capsys)
    assert rc == 2, (stdout, err)
    assert err.startswith("error: ") and err.count("\n") == 1
    assert expected.format(tmp=tmp_path) in err, err
    assert stdout == "", "nothing may run before the input is checked"
    assert not out.exists()
    assert time.perf_counter() - t0 < 20, "checked before any build"


@pytest.mark.parametrize("extra, expected", [
    (["--formulation", "radial,sag", "--starts", "6000"],
     "study: 12000 cases (1 sweep points x 6000 starts x 2 formulations x 1 methods), above the limit of 10000"),
    (["--formulation", "radial", "--sweep", "limit=1mm:2mm:100000000"],
     "study: 100000000 cases (100000000 sweep points x 1 starts x 1 formulations x 1 methods), above the limit"),
])
def test_study_beyond_the_size_limits_exits_2_at_once(tmp_path, extra, expected):
    """In a process of its own with a timeout: without the limits this built every case first (a hang)."""
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "casmbs.cli", "study", str(TINY), "--method", "nested", *extra,
                           "--out", str(out)], cwd=tmp_path, env=env, text=True, capture_output=True, timeout=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.startswith(f"error: {expected}") and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stdout == "" and not out.exists()


# -- item 12: no banners, no CasADi dumps -----------------------------------------------------------------

def test_qpoases_prints_no_banner(capfd):
    from casmbs.optim.filter_sqp import _qp_solver

    solver = _qp_solver(2, 1, "qpoases")
    assert solver is not None
    out = capfd.readouterr().out
    assert "qpOASES" not in out, out


def test_casadi_error_in_a_problem_file_is_one_short_line(tmp_path, capsys):
    path = tmp_path / "shape.py"
    path.write_text("import casadi as ca\n\nPARAMS = {}\n\n\ndef build(**overrides):\n"
                    "    x = ca.MX.sym('x', 2)\n    f = ca.Function('f', [x], [2 * x])\n"
                    "    return f(ca.DM([1, 2, 3]))\n")
    rc, _, err = _run(["simulate", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    assert err.count("\n") == 1 and "/casadi/" not in err, err
    assert "line 9: RuntimeError: Error in Function::call for 'f' [MXFunction]: Input 0 (i0) has mismatching shape" \
           in err
    assert err.endswith("(--debug: the whole message)\n")
    rc, _, err = _run(["--debug", "simulate", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "Allowed dimensions" in err
