"""Size rules of the casmbs package (issue 24): no module over 500 lines, no function over 80 lines.

Read from the source with :mod:`ast`. A module or function over its limit is allowed only in the allowlists
below, each entry with its measured size (a cap: the entry may not grow) and the reason; an entry that no
longer exceeds its limit must be removed, so the lists only shrink.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "casmbs"
MODULE_LINES = 500
FUNCTION_LINES = 80
OTHERS = "issue 24: other engineers' files this session"

#: module (path under casmbs/) -> (lines at most, why it may exceed MODULE_LINES)
MODULES_ALLOWED: dict[str, tuple[int, str]] = {
}

#: "path::qualified function name" -> (lines at most, why it may exceed FUNCTION_LINES)
FUNCTIONS_ALLOWED: dict[str, tuple[int, str]] = {
}


def _sources() -> dict[str, str]:
    return {p.relative_to(PACKAGE).as_posix(): p.read_text() for p in sorted(PACKAGE.rglob("*.py"))}


def module_lines() -> dict[str, int]:
    return {path: src.count("\n") + (0 if src.endswith("\n") or not src else 1) for path, src in _sources().items()}


def function_lines() -> dict[str, int]:
    """``path::Outer.name`` -> lines of each function and method, from its ``def`` to its last line."""
    out = {}
    for path, src in _sources().items():
        def visit(node, prefix):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    name = prefix + child.name
                    out[f"{path}::{name}"] = child.end_lineno - child.lineno + 1
                    visit(child, name + ".")
                elif isinstance(child, ast.ClassDef):
                    visit(child, prefix + child.name + ".")
                else:
                    visit(child, prefix)
        visit(ast.parse(src), "")
    return out


def _over(sizes: dict[str, int], limit: int, allowed: dict[str, tuple[int, str]]) -> tuple[list, list, list]:
    """(over the limit and not allowed, allowed but grown past the cap, allowed but no longer over)."""
    over = {k: n for k, n in sizes.items() if n > limit}
    return ([f"{k}: {n} lines" for k, n in over.items() if k not in allowed],
            [f"{k}: {over[k]} lines > cap {allowed[k][0]}" for k in allowed if k in over and over[k] > allowed[k][0]],
            [k for k in allowed if k not in over])


def test_no_module_over_its_limit():
    new, grown, stale = _over(module_lines(), MODULE_LINES, MODULES_ALLOWED)
    assert not new, f"modules over {MODULE_LINES} lines (split them, or allowlist with the reason): {new}"
    assert not grown, f"allowlisted modules grew: {grown}"
    assert not stale, f"allowlisted modules now within {MODULE_LINES} lines: remove them from the list: {stale}"


def test_no_function_over_its_limit():
    new, grown, stale = _over(function_lines(), FUNCTION_LINES, FUNCTIONS_ALLOWED)
    assert not new, f"functions over {FUNCTION_LINES} lines (split them, or allowlist with the reason): {new}"
    assert not grown, f"allowlisted functions grew: {grown}"
    assert not stale, f"allowlisted functions now within {FUNCTION_LINES} lines: remove them from the list: {stale}"


def test_every_allowance_names_its_reason():
    for key, (cap, why) in {**MODULES_ALLOWED, **FUNCTIONS_ALLOWED}.items():
        assert cap > 0 and why.startswith("issue 24"), (key, why)


def test_the_counters_see_a_long_function(tmp_path, monkeypatch):
    """The rules can fail: a synthetic 81-line function and 501-line module are found."""
    pkg = tmp_path / "casmbs"
    pkg.mkdir()
    (pkg / "long.py").write_text("def f():\n" + "    x = 1\n" * 80 + "\n" * 420)
    monkeypatch.setattr(__import__(__name__), "PACKAGE", pkg)
    assert function_lines() == {"long.py::f": 81}
    assert module_lines() == {"long.py": 501}
    assert _over(function_lines(), FUNCTION_LINES, {})[0] == ["long.py::f: 81 lines"]
