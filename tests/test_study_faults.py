"""casmbs study under faults: what it listens on, Ctrl-C on a large study, a lost or empty scheduler, limits.

Real clusters: a ``LocalCluster`` (the study's own) and, for the external-scheduler
cases, ``dask scheduler`` / ``dask worker`` processes. The cases are the SMALL robot,
method eqsl (about 0.5 s each in a warm worker). The listening sockets are read from
``/proc/net/tcp{,6}`` and matched to this process tree by socket inode.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pd = pytest.importorskip("pandas", reason="design studies need the study extra (dask[distributed], pandas, pyarrow)")
pytest.importorskip("distributed", reason="design studies need the study extra (dask[distributed], pandas, pyarrow)")
pytest.importorskip("pyarrow", reason="design studies need the study extra (dask[distributed], pandas, pyarrow)")

from casmbs.errors import InputError
from casmbs.study.cases import MAX_CASES, build_cases, check_case_count, parse_sweep
from casmbs.study.run import ROW_FILE, run_study

ROOT = Path(__file__).resolve().parents[1]
LOOPBACK = {"127.0.0.1", "::1"}
INTERRUPT_EXIT_S = 20.0     # Ctrl-C to exit: closing 2 workers (10 s bound each step), measured ~3 s


# -- the listening sockets of this process tree ------------------------------------------
def _tree(root: int) -> set:
    children: dict = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    pids, todo = set(), [root]
    while todo:
        pid = todo.pop()
        pids.add(pid)
        todo += children.get(pid, [])
    return pids


def _socket_inodes(pids) -> set:
    inodes = set()
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    return inodes


def _address(hex_ip: str) -> str:
    raw = bytes.fromhex(hex_ip)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))    # each 32-bit word little endian
    return socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6, words)


def listening(root: int = os.getpid()) -> list:
    """[(address, port)] of the TCP sockets in LISTEN state held by ``root`` and its descendants."""
    inodes = _socket_inodes(_tree(root))
    found = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:
                ip, port = f[1].split(":")
                found.append((_address(ip), int(port, 16)))
    return found


def _cases(robot_file, starts=1):
    return build_cases(str(robot_file), "eq22", "eqsl", starts=starts, small=True)


@pytest.mark.parametrize("dashboard", [False, True])
def test_the_local_cluster_listens_on_loopback_only(tmp_path, robot_file, dashboard):
    seen, info = [], {}

    def snapshot(event):         # during the study: the cluster is up
        seen.extend(listening())

    run_study(_cases(robot_file), tmp_path, workers=1, progress=snapshot, dashboard=dashboard,
              on_start=info.update)
    assert len(seen) >= 3, seen              # scheduler, nanny, worker at least
    assert {addr for addr, _ in seen} <= LOOPBACK, seen
    if dashboard:
        assert info["dashboard"].startswith("http://127.0.0.1:")
        port = int(info["dashboard"].split(":")[2].split("/")[0])
        assert ("127.0.0.1", port) in seen
    else:
        assert info["dashboard"] is None


# -- Ctrl-C on a large study (the CLI in its own process group, as a terminal's Ctrl-C) ---
def _cli(args, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "casmbs.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True, **kw)


def _rows_on_disk(out: Path) -> dict:
    rows = {}
    for path in out.glob(f"cases/*/{ROW_FILE}"):
        try:
            row = json.loads(path.read_text())
        except ValueError:          # being written (atomic rename: should not happen)
            continue
        rows[row["key"]] = row
    return rows


def _wait_for(predicate, timeout: float, what: str, proc=None):
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process ended first ({proc.returncode}): {proc.stderr.read()[-3000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(0.1)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_ctrl_c_on_a_large_study_exits_130_promptly_with_every_finished_case(tmp_path, robot_file):
    out = tmp_path / "study"
    proc = _cli(["study", str(robot_file), "--small", "--formulation", "eq22", "--method", "eqsl",
                 "--starts", "5000", "--workers", "2", "--out", str(out)])
    try:
        _wait_for(lambda: len(_rows_on_disk(out)) >= 3, 180, "three finished cases", proc)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=90)
        elapsed = time.monotonic() - t0
    finally:
        _stop(proc)
    assert proc.returncode == 130, err[-3000:]
    assert elapsed < INTERRUPT_EXIT_S, (elapsed, err[-3000:])
    assert "Traceback" not in err and "TimeoutError" not in err, err[-3000:]
    table = pd.read_parquet(out / "study.parquet")
    finished = _rows_on_disk(out)
    assert set(finished) <= set(table["key"]), "finished cases missing from the table"
    assert len(table) >= 3 and (table["status"] != "error").all()
    assert len(list(out.glob("cases/*"))) <= 2 * 4 + len(table)    # submitted in bounded batches, not all 5000


# -- an external scheduler that dies, or has no workers ------------------------------------
@pytest.fixture()
def scheduler(tmp_path):
    """A ``dask scheduler`` on 127.0.0.1 in its own process group: (process, address)."""
    file = tmp_path / "scheduler.json"
    proc = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                             "--port", "0", "--no-dashboard", "--scheduler-file", str(file)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_for(file.exists, 60, "the scheduler file", proc)
        _wait_for(lambda: json.loads(file.read_text() or "{}").get("address"), 10, "the scheduler address")
        yield proc, json.loads(file.read_text())["address"]
    finally:
        _stop(proc)


def test_a_scheduler_that_dies_mid_study_gives_one_clear_message(tmp_path, robot_file, scheduler):
    sched, address = scheduler
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                               "--nworkers", "1", "--resources", "casmbs_case=1", "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    out = tmp_path / "study"
    proc = _cli(["study", str(robot_file), "--small", "--formulation", "eq22", "--method", "eqsl", "--starts", "6",
                 "--scheduler", address, "--out", str(out)])
    try:
        _wait_for(lambda: (out / "study.parquet").exists() and len(pd.read_parquet(out / "study.parquet")) >= 1,
                  180, "a first row in the table", proc)
        os.killpg(sched.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        _stop(proc)
        _stop(worker)
    assert proc.returncode == 3, err[-3000:]
    assert "lost the Dask scheduler" in err and "run the same command again" in err, err[-3000:]
    assert "CancelledError" not in err and "Traceback" not in err, err[-3000:]
    table = pd.read_parquet(out / "study.parquet")
    assert 1 <= len(table) < 6 and (table["status"] != "error").all()


def test_a_scheduler_without_workers_is_reported_after_the_timeout(tmp_path, robot_file, scheduler):
    _, address = scheduler
    t0 = time.monotonic()
    proc = _cli(["study", str(robot_file), "--small", "--formulation", "eq22", "--method", "eqsl",
                 "--scheduler", address, "--worker-timeout", "2", "--out", str(tmp_path / "study")])
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        _stop(proc)
    assert proc.returncode == 3, err[-3000:]
    assert "no workers for 2 s" in err and address in err, err[-3000:]
    assert time.monotonic() - t0 < 60
    assert not list((tmp_path / "study").glob("cases/*"))       # nothing was submitted


# -- limits checked before any work ---------------------------------------------------------
def test_case_count_limit_names_the_count_and_the_limit():
    assert check_case_count([11, 3], 4, 2, 1) == 264
    with pytest.raises(InputError, match=rf"study: {2 * MAX_CASES} cases .* limit of {MAX_CASES} cases"):
        check_case_count([MAX_CASES], 1, 1, 2)


def test_too_many_starts_or_sweep_values_fail_before_any_build(robot_file, robot, monkeypatch):
    import casmbs.study.cases as cases_module

    def no_build(*args, **kwargs):
        raise AssertionError("a problem was built before the count was checked")

    monkeypatch.setattr(cases_module, "load_problem", no_build)
    t0 = time.monotonic()
    with pytest.raises(InputError, match=rf"{MAX_CASES + 1} cases .*limit of {MAX_CASES}"):
        build_cases(str(robot_file), "eq22", "eqsl", starts=MAX_CASES + 1, small=True)
    with pytest.raises(InputError, match=rf"{4 * (MAX_CASES // 2)} cases"):
        build_cases(str(robot_file), "eq22,eq23", "eqsl", starts=2, small=True,
                    sweeps=[f"limit=1mm:2mm:{MAX_CASES // 2}"])
    with pytest.raises(InputError, match=r"100000000 values, above the limit"):
        parse_sweep("limit=1mm:2mm:100000000", robot.PARAMS)
    assert time.monotonic() - t0 < 5.0


def test_the_compile_counter_passes_on_only_what_the_logger_would_show():
    """Counting compiles in a case or the warm-up must not print codegen's INFO records (a WARNING run)."""
    import logging

    from casmbs.study.run import _CompileCounter

    got = []

    class Keep(logging.Handler):
        def emit(self, record):
            got.append(record.getMessage())

    parent, codegen_log = logging.getLogger("casmbs"), logging.getLogger("casmbs.codegen")
    keep, level = Keep(logging.DEBUG), parent.level
    parent.addHandler(keep)
    parent.setLevel(logging.WARNING)
    try:
        with _CompileCounter() as counter:
            codegen_log.info("compiled ga_step in 1.0 s -> x.so")
            codegen_log.info("ga_step: not in the compile cache; using the uncompiled CasADi functions")
            codegen_log.warning("compile cache /x is not used")
    finally:
        parent.removeHandler(keep)
        parent.setLevel(level)
    assert counter.count == 1
    assert got == ["compile cache /x is not used"]
    assert codegen_log.propagate and codegen_log.level == logging.NOTSET


def test_an_interrupt_cancels_the_cases_in_flight_on_a_given_client(tmp_path, robot_file):
    """With the caller's client (kept open), the cases submitted but not finished are cancelled at once."""
    from dask.distributed import Client

    from casmbs.study.run import start_cluster

    cases = _cases(robot_file, starts=6)
    cluster = start_cluster(1)
    client = Client(cluster)
    try:
        def stop(event):
            raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt) as info:      # its traceback holds the study's futures
            run_study(cases, tmp_path, client=client, progress=stop)
        _wait_for(lambda: not any(client.processing().values()), 2.0, "no case left on the worker")
        assert len(list(tmp_path.glob("cases/*"))) < len(cases)
        del info
    finally:
        client.close()
        cluster.close()
