r"""Running a study's cases on a ``dask.distributed`` client; the table kept after every case.

Cluster. By default :func:`start_cluster` starts a ``LocalCluster`` of ``workers``
processes (one thread each; default: the cores) that the study closes at the
end; ``scheduler="tcp://host:8786"`` runs the same cases on an existing
cluster. Each case is one task (:func:`run_case`): a plain solve job
(:func:`casmbs.report.solve_job.run_solve_job`) in ``DIR/cases/<key>/``, which
returns one table row.

Fault tolerance. :func:`run_case` catches every exception of its case and
returns a row with ``status = "error"`` and the error text, so the study goes
on. A worker process that dies mid-case (segfault, ``os._exit``, out of
memory) has its case run once more elsewhere: the embedded scheduler allows
``ALLOWED_FAILURES = 1`` worker death per task (``distributed.scheduler.allowed-failures``;
set it on an external scheduler yourself), and ``submit(..., retries=1)``
re-runs a task that raised outside the case's own handler. A case lost twice
is recorded with the error, unless it had finished: every case also writes its row to
``cases/<key>/row.json``, which the study reads when the row was lost with a worker killed
after the case ended but before the client gathered the row. One case per worker at a time: the workers of
:func:`start_cluster` hold one unit of the resource ``CASE_RESOURCE`` and every case asks for
it whenever all the client's workers have it (start external workers with
``--resources casmbs_case=1`` for the same), so that a case that kills its worker takes
no other case down with it (without it the scheduler hands every ready case to the workers
at once, and all those queued on a dying worker count a death). The table (``study.parquet`` and ``study.csv``) is
rewritten atomically after every finished case, so an interrupt (Ctrl-C, a
lost scheduler) keeps every finished case; a re-run skips the cases whose
``key`` (inputs and code version, :func:`casmbs.study.cases.case_key`) is in
the table with a solver outcome (any status but ``"error"``: solves that ended
without success are kept too, they are deterministic), and runs the rest.

Warm workers. Before its cases are submitted, every distinct problem (file,
overrides) is built once in the client with the same compile rule as a case
(:class:`casmbs.dynamics.simulate.Simulator`, ``compile=None``) and, for the
nested methods, the sensitivity kernel: a kernel that needs compiling is
compiled once into the cache folder (``$CASMBS_CACHE``) and every worker loads
it from there. With an external cluster the cache folder must be one shared
folder (same ``$CASMBS_CACHE`` on a shared file system), else each worker
compiles once for itself. The simultaneous method's per-instance NLP
derivatives are not warmed (compiled by its first cases).
"""
from __future__ import annotations

import logging
import os
import time
import traceback
import uuid
from pathlib import Path
from typing import Callable

from ..errors import CasmbsError, InputError
from ..results import atomic_write_json
from .cases import Case, load_problem

log = logging.getLogger(__name__)

ALLOWED_FAILURES = 1          # worker deaths a case survives (embedded scheduler)
ROW_FILE = "row.json"          # each case's row, also in its folder
NUMERIC_COLUMNS = ("mass_kg", "wall_time_s", "max_constraint_mm", "kkt_stationarity")
CASE_RESOURCE = "casmbs_case"   # one unit per worker of start_cluster; every case asks for one
CASE_ENV = "CASMBS_STUDY_CASE"  # set to the case key while a case runs in a worker
CONNECT_TIMEOUT_S = 30.0      # connecting to an external scheduler


class _CompileCounter(logging.Handler):
    """Counts the libraries :mod:`casmbs.codegen` compiles (its "compiled ... in" records)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.count = 0

    def emit(self, record):
        if record.getMessage().startswith("compiled "):
            self.count += 1

    def __enter__(self):
        self._log = logging.getLogger("casmbs.codegen")
        self._level = self._log.level
        self._log.addHandler(self)
        if self._log.getEffectiveLevel() > logging.INFO:
            self._log.setLevel(logging.INFO)
        return self

    def __exit__(self, *exc):
        self._log.removeHandler(self)
        self._log.setLevel(self._level)


def _inputs_row(case: Case) -> dict:
    row = {"key": case.key, "case": case.index, "formulation": case.formulation, "method": case.method,
           "start": -1 if case.start is None else case.start}
    row.update({name: float(v) for name, v in case.sweep})
    for name, v0, lo, up in zip(case.design_names, case.design0, case.lower, case.upper):
        row[f"start_{name}_mm"] = 1e3 * v0
        row[f"lower_{name}_mm"], row[f"upper_{name}_mm"] = 1e3 * lo, 1e3 * up
    row["sets"] = ",".join(f"{k}={v}" for k, v in case.sets)
    row["options"] = ",".join(f"{k}={v}" for k, v in case.options)
    return row


def run_case(case: Case, folder: str) -> dict:
    """Solve one case in ``folder``; the row of the table (never raises for the case's own errors)."""
    import numpy as np

    from ..report.solve_job import run_solve_job

    t0, c0, started = time.perf_counter(), time.process_time(), time.time()
    row = _inputs_row(case)
    row.update({"status": "error", "success": False, "mass_kg": np.nan, "iterations": -1,
                "dynamic_simulations": -1, "wall_time_s": np.nan, "max_constraint_mm": np.nan,
                "kkt_stationarity": np.nan, "kkt_error": "", "error": ""})
    previous, compiles = os.environ.get(CASE_ENV), None
    os.environ[CASE_ENV] = case.key
    try:
        with _CompileCounter() as compiles:
            _, problem = load_problem(case.problem, case.small, case.overrides())
            result = run_solve_job(problem, case.formulation, case.method, np.asarray(case.design0),
                                   dict(case.options), Path(folder), progress=lambda msg: None)
        kkt = result.extra.get("kkt", {})
        row.update({"status": result.status, "success": bool(result.success), "mass_kg": float(result.mass_kg),
                    "iterations": int(result.iterations), "dynamic_simulations": int(result.dynamic_simulations),
                    "wall_time_s": float(result.wall_time_s),
                    "max_constraint_mm": float(result.max_constraint_mm),
                    "kkt_stationarity": float(kkt.get("stationarity", np.nan)), "kkt_error": kkt.get("error", "")})
        row.update({f"{n}_mm": 1e3 * float(v) for n, v in zip(case.design_names, result.design)})
    except Exception as exc:  # noqa: BLE001 - a case's failure is recorded, the study goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        row["error"] = f"{exc.__class__.__name__}: {exc}{where}"
    finally:
        if previous is None:
            os.environ.pop(CASE_ENV, None)
        else:
            os.environ[CASE_ENV] = previous
    row["compiled_libraries"] = int(getattr(compiles, "count", 0))
    row["case_time_s"] = time.perf_counter() - t0
    row["case_cpu_s"] = time.process_time() - c0
    row["started_unix_s"] = started
    row["pid"] = os.getpid()
    row["folder"] = str(folder)
    atomic_write_json(Path(folder) / ROW_FILE, row)   # survives a worker that dies before the row is gathered
    return row


def _recovered_row(case: Case, folder: Path, since: float) -> dict | None:
    """The row a case wrote in ``folder`` during this run (its result lost with its worker), else None."""
    import json

    try:
        row = json.loads((folder / ROW_FILE).read_text())
    except (OSError, ValueError):
        return None
    if row.get("key") != case.key or float(row.get("started_unix_s") or 0.0) < since:
        return None
    row["recovered_from"] = str(folder / ROW_FILE)
    return {k: (float("nan") if v is None and k in NUMERIC_COLUMNS else v) for k, v in row.items()}


def warm(case: Case, modes=()) -> dict:
    """Build (and compile, where a case would) the kernels of ``case``'s problem and formulation.

    ``modes``: the sensitivity modes (``forward``, ``adjoint``) whose functions the cases use.
    """
    from ..design.sensitivities import ConstraintSensitivities

    t0 = time.perf_counter()
    with _CompileCounter() as compiles:
        _, problem = load_problem(case.problem, case.small, case.overrides())
        ev = ConstraintSensitivities(problem, case.formulation)
        for mode in sorted(modes):
            ev.function(mode)
    return {"problem": case.problem, "overrides": case.overrides(), "formulation": case.formulation,
            "compiled_libraries": compiles.count, "time_s": time.perf_counter() - t0,
            "simulator_compiled": bool(ev.sim.compiled)}


def start_cluster(workers: int | None = None):
    """A ``LocalCluster`` of ``workers`` single-threaded processes (default: the cores)."""
    import dask
    from dask.distributed import LocalCluster

    n = (os.cpu_count() or 1) if workers is None else workers
    if not (isinstance(n, int) and n >= 1):
        raise InputError(f"--workers: must be an integer >= 1, got {workers!r}")
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                            resources={CASE_RESOURCE: 1},
                            scheduler_kwargs={"dashboard": False}, silence_logs=logging.ERROR)


def _case_resources(client) -> dict | None:
    """``{CASE_RESOURCE: 1}`` if every worker of ``client`` holds that resource (else None: plain tasks)."""
    workers = client.scheduler_info().get("workers", {})
    has = [CASE_RESOURCE in (w.get("resources") or {}) for w in workers.values()]
    return {CASE_RESOURCE: 1} if has and all(has) else None


def _warm_key(case: Case) -> tuple:
    return case.problem, case.small, tuple(sorted(case.overrides().items())), case.formulation


def _sensitivity_mode(case: Case):
    """The sensitivity mode a case's method builds (nested only), else None."""
    return dict(case.options).get("sensitivity", "forward") if case.method == "nested" else None


def run_study(cases: list, out, *, client=None, workers: int | None = None, scheduler: str | None = None,
              progress: Callable = lambda event: None, warm_kernels: bool = True) -> dict:
    """Run ``cases`` (skipping those already in ``out``'s table); the table is kept after every case.

    ``client``: an existing ``dask.distributed.Client`` (kept open), else one on
    ``scheduler`` (an address), else on an embedded :func:`start_cluster` of
    ``workers``. ``progress(event)`` gets a dict per finished case: ``row``,
    ``done``, ``failed``, ``remaining``, ``total``, ``skipped``. Returns
    ``{"rows", "skipped", "ran", "warm", "wall_time_s"}``.
    """
    from dask.distributed import Client, as_completed
    from distributed.comm.core import CommClosedError

    from .table import read_table, write_table

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys = {c.key for c in cases}
    if len(keys) != len(cases):
        raise InputError("cases: two cases have the same inputs (key); remove the duplicates")
    kept = {r["key"]: r for r in read_table(out) if r["key"] in keys and r["status"] != "error"}
    todo = [c for c in cases if c.key not in kept]
    rows = dict(kept)
    t0 = time.perf_counter()
    own_cluster = own_client = None
    chatter = logging.getLogger("distributed")
    chatter_level = chatter.level
    if not log.isEnabledFor(logging.INFO):     # dask's INFO records on start and close, unless asked for
        chatter.setLevel(logging.ERROR)
    if todo and client is None:
        if scheduler is not None:
            try:
                own_client = client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                chatter.setLevel(chatter_level)
                raise CasmbsError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from None
        else:
            own_cluster = start_cluster(workers)
            own_client = client = Client(own_cluster)
    warmed, futures, pending = {}, [], set()
    run_started = time.time()        # a case's row.json older than this is from an earlier run
    token = uuid.uuid4().hex[:8]     # task keys unique per run: a cancelled task of a previous run never answers
    failed = sum(1 for r in kept.values() if not r["success"])
    try:
        write_table(out, [rows[c.key] for c in cases if c.key in rows])
        modes: dict = {}
        for case in todo:
            modes.setdefault(_warm_key(case), set()).add(_sensitivity_mode(case))
        resources = _case_resources(client) if todo else None
        for case in todo:
            wk = _warm_key(case)
            if warm_kernels and wk not in warmed:
                warmed[wk] = warm(case, modes[wk] - {None})
            futures.append(client.submit(run_case, case, str(out / "cases" / case.key),
                                         key=f"case-{case.key}-{token}", pure=False, retries=1,
                                         resources=resources))
        by_key = {f.key: c for f, c in zip(futures, todo)}
        pending = set(futures)
        for fut in as_completed(futures) if futures else ():
            pending.discard(fut)
            case = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the worker died twice on this case
                row = _recovered_row(case, out / "cases" / case.key, run_started)
                if row is None:
                    row = _inputs_row(case)
                    row.update({"status": "error", "success": False, "error": f"{exc.__class__.__name__}: {exc}",
                                "folder": str(out / "cases" / case.key)})
            rows[case.key] = row
            failed += not row["success"]
            write_table(out, [rows[c.key] for c in cases if c.key in rows])
            progress({"row": row, "case": case, "done": len(rows), "failed": failed,
                      "remaining": len(cases) - len(rows), "total": len(cases), "skipped": len(kept)})
    except CommClosedError as exc:   # the scheduler is gone
        raise CasmbsError(f"study: lost the Dask scheduler ({exc.__class__.__name__}: {exc}); the {len(rows)} "
                          f"finished cases are kept in {out / 'study.parquet'}; run the same command again to "
                          "run the rest") from exc
    finally:
        if pending:
            try:
                client.cancel(list(pending))
            except Exception:  # noqa: BLE001 - the scheduler may be gone already
                pass
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
        chatter.setLevel(chatter_level)
    return {"rows": [rows[c.key] for c in cases], "skipped": len(kept), "ran": len(todo),
            "warm": list(warmed.values()), "wall_time_s": time.perf_counter() - t0}
