"""The CLI's ``--method`` reads the methods registry (:data:`casmbs.methods.METHODS`), issue 24 item "drift".

The help of ``casmbs solve --method`` and ``casmbs study --method`` lists the registry, a method registered
there is a method of ``casmbs solve`` (here the nested solve under a new name, on tests/tiny_tube.py), and a
name not registered is refused naming it and the known ones, exit status 2, before the problem file is read.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from casmbs import methods
from casmbs.cli import build_parser, main
from casmbs.errors import InputError

TINY = Path(__file__).resolve().parent / "tiny_tube.py"
NEW = "nested-renamed"


@pytest.fixture
def registered(monkeypatch):
    """The registry with one method more: the nested solve under the name :data:`NEW`."""
    monkeypatch.setitem(methods.METHODS, NEW, "casmbs.methods.nested:solve")
    return NEW


def _help(command: str) -> str:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return next(a.help for a in sub.choices[command]._actions if a.dest == "method")


@pytest.mark.parametrize("command", ["solve", "study"])
def test_method_help_lists_the_registry(command):
    assert all(name in _help(command) for name in methods.METHODS)


@pytest.mark.parametrize("command", ["solve", "study"])
def test_a_newly_registered_method_shows_up_in_the_help(registered, command):
    assert registered in _help(command)


def test_a_newly_registered_method_solves(registered, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["solve", str(TINY), "--formulation", "radial", "--method", registered, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert json.loads((out / "result.json").read_text())["success"] is True


@pytest.mark.parametrize("args", [
    ["solve", "no/such/problem.py", "--formulation", "f", "--method", "bogus"],
    ["study", "no/such/problem.py", "--formulation", "f", "--method", "nested,bogus"],
])
def test_an_unknown_method_is_refused_before_the_problem_is_read(args, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(args + ["--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "unknown 'bogus'" in err and "no/such/problem.py" not in err
    assert f"(known: {', '.join(methods.METHODS)})" in err
    assert not out.exists()


def test_get_method_names_the_unknown_method():
    with pytest.raises(InputError, match=r"method: unknown 'bogus', expected one of \['eqsl'"):
        methods.get_method("bogus")


def test_casmbs_options_names_a_registered_method_without_declarations(registered, capsys):
    """``casmbs options`` on a method registered only in ``METHODS`` says its options are not declared,
    instead of a KeyError traceback (and the full list still prints)."""
    assert main(["options", registered]) == 0
    assert "not declared yet" in capsys.readouterr().out
    assert main(["options"]) == 0
