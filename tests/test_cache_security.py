"""The compile cache (casmbs.codegen) under hostile or broken contents.

A library in the cache is code that runs as the user who loads it, so the cache
must not load one that somebody else could have put there: a folder writable by
group or others, a folder or a library owned by another user. A truncated library
(SIGBUS when loaded) is found by its checksum record and compiled again; the
temporary files of a compile killed by SIGTERM are removed by the next compile.

The planted library is a real shared object whose constructor writes a marker file
(compiled with the system C compiler), placed under the exact name the cache expects
and with a matching checksum record, so that only the trust rule can keep it out.
Ownership by another user is made with ``os.chown`` (needs root), else skipped.
"""
from __future__ import annotations

import hashlib
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs import codegen

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="needs a C compiler")

ROOT = Path(__file__).resolve().parents[1]
NOBODY = 65534
RECORD = ".sha256"     # the checksum record beside each library: "<sha256 hex> <size in bytes>"
VALUE_TOL = 1e-12      # compiled and CasADi-VM values: the same operations in the same order
X, P = [0.3, 0.5, 0.7], [0.2, 0.9]

PROBE = '''
import casadi as ca
def probe_function():
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0] * p[0]) + x[1] ** 2, ca.atan2(x[2], p[1]) * x[0], ca.exp(x[1] * p[0]))
    return ca.Function("sec_probe", [x, p], [y], ["x", "p"], ["y"])
'''
exec(PROBE)     # defines probe_function, the same in the subprocesses below

PLANTED_C = r'''
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen("%s", "w");
    if (f) { fputs("planted library ran\n", f); fclose(f); }
}
'''


@pytest.fixture(autouse=True)
def private_home(tmp_path, monkeypatch):
    """A HOME of its own (the private fallback cache is ~/.cache/casmbs), default compiler, no CASMBS_* settings."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    for name in ("CASMBS_CACHE", "CASMBS_COMPILE", "CASMBS_CFLAGS", "CC"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(codegen, "_warned", set(), raising=False)   # warn again in every test
    return home


def expected_name(tmp_path) -> str:
    """The file name the cache gives the probe's library (compiled once in a scratch folder)."""
    res = codegen.compile_functions([probe_function()], cache_dir=tmp_path / "scratch")
    assert res.compiled, res.message
    return Path(res.library).name


def plant(folder: Path, name: str, marker: Path) -> Path:
    """A library with a constructor that writes ``marker``, at ``folder/name``, with a matching record."""
    src = folder.parent / "planted.c"
    src.write_text(PLANTED_C % marker)
    lib = folder / name
    subprocess.run([codegen.compiler(), "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    lib.chmod(0o755)
    data = lib.read_bytes()
    (folder / (name + RECORD)).write_text(f"{hashlib.sha256(data).hexdigest()} {len(data)}\n")
    return lib


def assert_probe_values(res):
    assert res.compiled, res.message
    f = probe_function()
    np.testing.assert_allclose(np.asarray(res.functions["sec_probe"](X, P)), np.asarray(f(X, P)),
                               rtol=VALUE_TOL, atol=0)


def test_a_new_cache_folder_is_private(tmp_path, monkeypatch):
    monkeypatch.setenv("CASMBS_CACHE", str(tmp_path / "new" / "cache"))
    old = os.umask(0o002)            # a permissive umask (user private groups) must not matter
    try:
        res = codegen.compile_functions([probe_function()])
    finally:
        os.umask(old)
    folder = tmp_path / "new" / "cache"
    assert (folder.stat().st_mode & 0o777) == 0o700
    assert Path(res.library).parent == folder
    assert (Path(res.library).stat().st_mode & 0o022) == 0     # the library: not group- or world-writable
    assert_probe_values(res)


def test_a_planted_library_in_a_world_writable_folder_is_not_loaded(tmp_path, private_home, caplog):
    name = expected_name(tmp_path)
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    marker = tmp_path / "marker"
    plant(shared, name, marker)
    with caplog.at_level(logging.WARNING, logger="casmbs.codegen"):
        res = codegen.compile_functions([probe_function()], cache_dir=shared)
    assert not marker.exists(), "the planted library was loaded and ran"
    assert Path(res.library).parent == private_home / ".cache" / "casmbs"
    text = " ".join(r.getMessage() for r in caplog.records)
    assert str(shared) in text and "writable by group and others (mode 777)" in text
    assert_probe_values(res)


def test_a_cache_folder_owned_by_another_user_is_not_used(tmp_path, private_home, caplog):
    if os.getuid() != 0:
        pytest.skip("chown to another user needs root")
    name = expected_name(tmp_path)
    theirs = tmp_path / "theirs"
    theirs.mkdir(mode=0o755)
    marker = tmp_path / "marker"
    plant(theirs, name, marker)
    os.chown(theirs, NOBODY, NOBODY)
    with caplog.at_level(logging.WARNING, logger="casmbs.codegen"):
        res = codegen.compile_functions([probe_function()], cache_dir=theirs)
    assert not marker.exists(), "the planted library was loaded and ran"
    assert f"owned by uid {NOBODY}" in " ".join(r.getMessage() for r in caplog.records)
    assert Path(res.library).parent == private_home / ".cache" / "casmbs"
    assert_probe_values(res)


def test_a_library_owned_by_another_user_is_compiled_again(tmp_path, caplog):
    if os.getuid() != 0:
        pytest.skip("chown to another user needs root")
    name = expected_name(tmp_path)
    mine = tmp_path / "mine"
    mine.mkdir(mode=0o700)
    marker = tmp_path / "marker"
    lib = plant(mine, name, marker)
    os.chown(lib, NOBODY, NOBODY)
    with caplog.at_level(logging.WARNING, logger="casmbs.codegen"):
        res = codegen.compile_functions([probe_function()], cache_dir=mine)
    assert not marker.exists(), "the planted library was loaded and ran"
    assert res.library == str(lib) and not res.cache_hit
    assert lib.stat().st_uid == os.getuid()          # replaced by our own build
    assert f"owned by uid {NOBODY}" in " ".join(r.getMessage() for r in caplog.records)
    assert_probe_values(res)


def _run_probe(cache: Path, env=None) -> subprocess.CompletedProcess:
    """Compile (or load) the probe into ``cache`` in a fresh Python process; prints hit and values."""
    script = PROBE + textwrap.dedent(f'''
        from casmbs import codegen
        res = codegen.compile_functions([probe_function()], cache_dir={str(cache)!r})
        print(res.compiled, res.cache_hit, list(map(float, res.functions["sec_probe"]({X}, {P}).full().ravel())))
    ''')
    full = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=full, timeout=300)


def test_a_truncated_library_is_detected_and_compiled_again(tmp_path):
    cache = tmp_path / "cache"
    first = _run_probe(cache)             # not in this process: it would have the library mapped (SIGBUS)
    assert first.returncode == 0 and first.stdout.split(" ", 2)[:2] == ["True", "False"], first.stderr[-2000:]
    (lib,) = cache.glob("*.so")
    size = lib.stat().st_size
    with open(lib, "r+b") as fh:          # in place, as a full disk or an interrupted copy leaves it
        fh.truncate(size // 2)
    out = _run_probe(cache)
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    compiled, hit, values = out.stdout.split(" ", 2)
    assert (compiled, hit) == ("True", "False")
    np.testing.assert_allclose(eval(values), np.asarray(probe_function()(X, P)).ravel(), rtol=VALUE_TOL, atol=0)
    assert lib.stat().st_size == size
    again = _run_probe(cache)
    assert again.returncode == 0 and again.stdout.split(" ", 2)[:2] == ["True", "True"], again.stderr[-2000:]


def test_a_compile_stopped_by_sigterm_leaves_no_temporary_files_for_good(tmp_path):
    """SIGTERM kills the process mid-compile (its files stay); the next compile in the folder removes them."""
    slow = tmp_path / "slowcc"
    slow.write_text(f'#!/bin/sh\n[ "$1" = --version ] && exec {codegen.compiler()} --version\n'
                    f'sleep 60\nexec {codegen.compiler()} "$@"\n')
    slow.chmod(0o755)
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    child = subprocess.Popen([sys.executable, "-c", PROBE + textwrap.dedent(f'''
        from casmbs import codegen
        codegen.compile_functions([probe_function()], cache_dir={str(cache)!r})
    ''')], env={**os.environ, "PYTHONPATH": str(ROOT), "CC": str(slow)})
    try:
        deadline = time.monotonic() + 120
        while not list(cache.glob("*.so.tmp")) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert list(cache.glob("*.c")), "the child never started compiling"
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=30) == -signal.SIGTERM
    finally:
        if child.poll() is None:
            child.kill()
    left = sorted(p.name for p in cache.iterdir())
    assert any(n.endswith(".c") for n in left), left       # what the dead process left
    res = codegen.compile_functions([probe_function()], cache_dir=cache)
    assert_probe_values(res)
    name = Path(res.library).name
    assert sorted(p.name for p in cache.iterdir()) == [name, name + RECORD]


def test_an_exception_during_the_compile_removes_its_temporary_files(tmp_path, monkeypatch):
    cache = tmp_path / "cache"

    def interrupted(*args, **kwargs):
        assert list(cache.glob("*.c"))           # the source is written when the compiler starts
        raise KeyboardInterrupt

    monkeypatch.setattr(codegen, "run_compiler", interrupted)     # the compiler call (its own process group)
    monkeypatch.setattr(codegen, "_compiler_identity", lambda cc: "cc (test)")
    with pytest.raises(KeyboardInterrupt):
        codegen.compile_functions([probe_function()], cache_dir=cache)
    assert list(cache.iterdir()) == []
