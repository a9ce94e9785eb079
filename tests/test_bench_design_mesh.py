"""scripts/bench_design_mesh.py's measurement of a solve: the peak of its process tree and its own peak apart.

``wait4``'s ``ru_maxrss`` is the largest resident set among the child and its waited-for descendants (a C
compiler building a kernel library is one), so a solve's own memory is read from its ``VmHWM`` as it runs."""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("bench_design_mesh", ROOT / "scripts" / "bench_design_mesh.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="VmHWM is Linux's")
def test_run_child_tells_the_solves_own_peak_from_its_descendants():
    """A child of about 10 MB whose own child takes 300 MB: wait4 reports the 300 MB, the own peak the child's."""
    grandchild = "b = b'x' * (300 * 2**20); import time; time.sleep(1.5)"
    child = f"import subprocess, sys, time; subprocess.run([sys.executable, '-c', {grandchild!r}]); time.sleep(1.0)"
    run = _script().run_child([sys.executable, "-c", child], dict(os.environ))
    assert run["exit_code"] == 0
    assert run["peak_rss_mb"] >= 300
    assert run["own_peak_rss_mb"] is not None and run["own_peak_rss_mb"] <= 100
