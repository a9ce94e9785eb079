"""Mesh convergence of the robot's element-wise optimum with the design filter (issue 26, item 3).

For each design mesh (``design_elements`` per link, default 2, 10, 25, 50; outer diameters only,
wall ``wall_ratio d``) it solves Eq. (22) of problems/robot_2dof.py by the nested method with the
hat filter of radius ``--radius`` (m, default 0.05) along each link (:mod:`casmbs.design.filters`),
one ``casmbs solve`` per mesh in ``OUT/n<N>/`` (``--reuse`` keeps a finished ``result.json``; the solve's
CPU seconds and peak RSS in ``OUT/n<N>/run.json``: ``peak_rss_mb`` that of the solve or of its largest
descendant, the C compiler of a kernel library included (``wait4``), ``own_peak_rss_mb`` the solve's own; meshes of at least ``--compile-from`` per link run with
``CASMBS_COMPILE=1``). After each mesh a progress line and ``OUT/table.json`` (every finished row, written
atomically: an interrupt keeps the finished meshes). At the end it prints the optimal mass, its change against the previous mesh, the physical (filtered) diameters
at the roots and ends of the links, iterations, simulations, wall and CPU time, peak RSS, the driver and the
final KKT check's relative stationarity; the figure
``OUT/diameters.png`` draws the physical diameter along each link for every mesh
(:func:`casmbs.report.design_plots.plot_section_profiles`). With the filter, meshes whose spacing
(0.6 m / N) is at least the radius see the identity (unfiltered element-wise designs).

    PYTHONPATH=$PWD python scripts/bench_design_mesh.py [--sizes 2,10,25,50] [--radius 0.05] \\
        [--formulation eq22] [--solver-option k=v ...] [--small] [--reuse] [--compile-from 250] \\
        [--start-from OUT/n50/result.json] --out runs/mesh

``--start-from RESULT`` starts each mesh from that result's diameters resampled linearly along each link
(:func:`casmbs.design.filters.resample_uniform`; ``OUT/n<N>/run.json`` and the table's rows record it) instead
of the problem's uniform start ``d0``: a coarse optimum as a fine mesh's start.

Above 8 constraint values per gradient and about 50 design elements per link give ``--solver-option
checkpoint=uniform --solver-option adjoint_memory_mb=300``: the stored trajectory's seeds (4 r x 72 x 1321
numbers; the process took 7.6 GB at 50 per link in its first gradient without checkpointing).

Measured (2026-12-24, 2 cores shared by 8 engineers, load 13-20, so the wall times are 5-10x those of a quiet
machine; the full grid with ``CASMBS_COMPILE=1``; ``--sizes 2,10,25`` and ``--small --sizes 2,10,25,50``)::

    robot eq22, nested, filter radius 0.05 m: optimum against the design mesh (physical diameters, mm)
    N/link  n_d  mass [kg]    change  link1 root..end  link2 root..end max c [mm]   it  sims wall [s]  status
         2    4    1.20087             45.31.. 32.26   37.90.. 26.73     1.0000   12    17    174.7  Solve_Succeeded
        10   20    1.08592   -9.572%   46.80.. 20.00   40.48.. 20.00     1.0000   35    55    479.9  Solve_Succeeded
        25   50    1.08279   -0.288%   47.25.. 20.00   40.89.. 20.00     1.0000   57    88   2275.7  Solve_Succeeded
    robot eq22 SMALL, nested, filter radius 0.05 m: optimum against the design mesh (physical diameters, mm)
         2    4    1.14896             42.81.. 30.70   38.79.. 27.14     1.0000    8    13     19.8  Solve_Succeeded
        10   20    1.05258   -8.389%   45.10.. 20.00   40.92.. 20.00     1.0000   34    48    114.1  Solve_Succeeded
        25   50    1.04958   -0.284%   45.54.. 20.00   41.34.. 20.00     1.0000   55    75    379.5  Solve_Succeeded
        50  100    1.04910   -0.046%   45.69.. 20.00   41.49.. 20.00     1.0000   54    75    591.2  Solve_Succeeded

The full grid at 50 per link was not finished: its forward sensitivities (100 directions) took minutes per
iteration at this load, and its 67-value adjoint reached 4.8 GB before it was stopped.

Measured (2026-12-25, load 11-14 on 2 cores; the design filter applied outside the compiled kernels,
casmbs/dynamics/step_kernels.py ``outside_filter``; ``--sizes 2,10 --solver-option checkpoint=uniform
--solver-option adjoint_memory_mb=300`` and ``--sizes 50`` with ``--solver-option driver=mma`` as well)::

     2    4    1.20087             45.31.. 32.26   37.90.. 26.73     1.0000   12    17    114.4     21.9      217  Solve_Succeeded
    10   20    1.08592   -9.572%   46.80.. 20.00   40.48.. 20.00     1.0000   35    55    814.0    109.1      322  Solve_Succeeded
    50  100    1.08224   -0.339%   47.37.. 20.00   41.05.. 20.00     1.0002  100   101   5366.1   1358.3     1095  Maximum_Iterations_Exceeded

(50 per link by MMA: at 1.08231-1.08235 kg on the limit for most of iterations 10-100, with excursions, and its KKT
test not met by 100 iterations; docs/large-scale.md).

Measured (2026-12-25, load 5-14 on 2 cores; MMA's approximations in the filtered design,
casmbs/optim/mma_mapped.py, the default with a filter; ``--sizes 50 --solver-option driver=mma
--solver-option checkpoint=uniform --solver-option adjoint_memory_mb=300``, from the problem's start d0)::

    50  100    1.08229   -0.334%   47.40.. 20.00   41.03.. 20.00     1.0000   15    16    872.4    237.6     1082    mma  7.8e-07  Solve_Succeeded

(the filter SQP from the former run's plateau iterate: 1.0822868 kg too, 31 iterations, 38 simulations, 462 s CPU,
Solved_To_Acceptable_Level, stationarity 4.3e-5.)

Measured (2026-12-25, load 6-9 on 2 cores, 27 % of a core; ``CASMBS_COMPILE=1 ... --sizes 500 --solver-option
driver=mma --solver-option checkpoint=binomial --solver-option adjoint_memory_mb=300 --start-from
OUT/n50/result.json``, interrupted after 5 iterations, MMA creeping by 1e-6 relative per iteration; then the same
with ``--solver-option max_iter=1 --start-from`` its result, for the final KKT check)::

   500 1000    1.08211             47.55.. 20.00   41.17.. 20.00     1.0000    5     6   3186.5    908.1     1901  interrupted
   500 1000    1.08211             47.55.. 20.00   41.17.. 20.00     1.0000    1     2    786.7    611.6     3045     3045    mma  4.7e-03  Maximum_Iterations_Exceeded

(1.0821064 and 1.0821059 kg, -0.0167 % from 50 per link; the 3045 MB is the solve's own, in the KKT check's
second checkpointed adjoint; the optimizer stood at 1773 MB: docs/large-scale.md.)
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from casmbs.design.problem import load_problem_module
from casmbs.results import atomic_write_json

PROBLEM = "problems/robot_2dof.py"
TABLE = "table.json"


def overrides(n: int, radius: float, small: bool) -> dict:
    mod = load_problem_module(PROBLEM)
    return {**(mod.SMALL if small else {}), "design_elements": n, "filter_radius": radius}


def start_design(n: int, args) -> str | None:
    """``--design`` text (mm, declared order) of the ``--start-from`` result carried to ``n`` per link, or None.

    The coarse result's diameters (``design_si``: link 1 from the base, then link 2; diameters only, as
    this script designs them) are resampled per link (:func:`casmbs.design.filters.resample_uniform`) and
    kept inside the bounds to round-off."""
    if args.start_from is None:
        return None
    from casmbs.design.filters import resample_uniform
    d = np.asarray(json.loads(Path(args.start_from).read_text())["design_si"], dtype=float)
    if d.size % 2:
        raise SystemExit(f"[mesh] --start-from {args.start_from}: {d.size} design values, expected 2 links' diameters")
    m = d.size // 2
    mod = load_problem_module(PROBLEM)
    p = {**mod.PARAMS, **overrides(n, args.radius, args.small)}
    fine = np.concatenate([resample_uniform(d[:m], n), resample_uniform(d[m:], n)])
    fine = np.clip(fine, p["d_min"], p["d_max"])
    return ",".join(f"{v * 1e3:.12g}" for v in fine)


def command(n: int, args, folder: Path) -> list:
    cmd = [sys.executable, "-m", "casmbs.cli", "solve", PROBLEM, "--formulation", args.formulation,
           "--method", "nested", "--out", str(folder), "--set", f"design_elements={n}",
           "--set", f"filter_radius={args.radius}"]
    cmd += ["--small"] if args.small else []
    start = start_design(n, args)
    cmd += [] if start is None else ["--design", start]
    for opt in args.solver_option:
        cmd += ["--solver-option", opt]
    return cmd


#: seconds between two readings of the solve's own high-water mark (``VmHWM``)
HWM_POLL_S = 0.5


def high_water_mb(pid: int) -> float | None:
    """The peak resident set (MB) of process ``pid`` itself so far (Linux ``/proc/<pid>/status`` ``VmHWM``), or
    None (no such file or field: not Linux, or the process has exited)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return None


def run_child(cmd: list, env: dict) -> dict:
    """Run ``cmd`` to its end: its exit code, CPU seconds (user + system), ``peak_rss_mb`` by ``wait4`` (the
    largest resident set of the solve and of its descendants: the C compiler of a kernel library is one) and
    ``own_peak_rss_mb``, the solve's own (``VmHWM`` read every :data:`HWM_POLL_S` s; a peak in its last
    reading's interval is missed; None off Linux)."""
    import threading
    child = subprocess.Popen(cmd, env=env)
    own, done = [], threading.Event()

    def watch():
        while not done.wait(HWM_POLL_S):
            mb = high_water_mb(child.pid)
            if mb is not None:
                own.append(mb)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        _, status, usage = os.wait4(child.pid, 0)
    except KeyboardInterrupt:       # the child got the same SIGINT: let it write its result, then stop
        child.wait()
        raise
    finally:
        done.set()
    watcher.join()
    child.returncode = os.waitstatus_to_exitcode(status)
    return {"exit_code": child.returncode, "cpu_s": usage.ru_utime + usage.ru_stime,
            "peak_rss_mb": usage.ru_maxrss / 1024.0, "own_peak_rss_mb": max(own) if own else None}


def solve(n: int, args, out: Path) -> dict:
    """result.json of one mesh (solved unless kept with --reuse), with the child's ``run`` record
    (exit code, CPU s, peak RSS) when it was solved here, kept in ``OUT/n<N>/run.json``."""
    folder = out / f"n{n}"
    res, run = folder / "result.json", folder / "run.json"
    if not (args.reuse and res.is_file()):
        cmd = command(n, args, folder)
        env = dict(os.environ)
        if args.compile_from and n >= args.compile_from:
            env["CASMBS_COMPILE"] = "1"
        shown = [c if not (k and cmd[k - 1] == "--design") else f"<{args.start_from} resampled>"
                 for k, c in enumerate(cmd)]
        print(f"[mesh] solving {n} design elements per link{' (CASMBS_COMPILE=1)' if 'CASMBS_COMPILE' in env else ''}"
              f": {' '.join(shown)}", file=sys.stderr, flush=True)
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_json(run, {"command": shown, "start_from": args.start_from, **run_child(cmd, env)})
    if not res.is_file():
        raise SystemExit(f"[mesh] {n} per link: no {res} (the solve stopped before writing it)")
    data = json.loads(res.read_text())
    data["run"] = json.loads(run.read_text()) if run.is_file() else {}
    return data


def row(n: int, data: dict, args) -> dict:
    """The table's row of one mesh (JSON-ready) and its problem and design for the figure."""
    mod = load_problem_module(PROBLEM)
    pb = mod.build(**overrides(n, args.radius, args.small))
    d = np.asarray(data["design_si"])
    dp = np.asarray(pb.physical_design(d))
    kkt = data.get("kkt") or {}
    return {"n": n, "variables": int(d.size), "mass_kg": data["mass_kg"], "success": data["success"],
            "status": data["status"], "iterations": data["iterations"], "simulations": data["dynamic_simulations"],
            "wall_s": data["wall_time_s"], "cpu_s": data["run"].get("cpu_s"),
            "peak_rss_mb": data["run"].get("peak_rss_mb"), "own_peak_rss_mb": data["run"].get("own_peak_rss_mb"),
            "max_constraint_mm": data["max_constraint_mm"],
            "kkt": kkt.get("stationarity"), "driver": data.get("driver"),
            "start_from": data["run"].get("start_from"),
            "link1_mm": [dp[0] * 1e3, dp[n - 1] * 1e3], "link2_mm": [dp[n] * 1e3, dp[2 * n - 1] * 1e3],
            "physical_design_mm": (dp * 1e3).tolist()}, (pb, d)


def header(args) -> str:
    return (f"robot {args.formulation}{' SMALL' if args.small else ''}, nested, filter radius {args.radius:g} m: "
            f"optimum against the design mesh (physical diameters, mm)\n"
            f"{'N/link':>6} {'n_d':>4} {'mass [kg]':>10} {'change':>9} {'link1 root..end':>16} "
            f"{'link2 root..end':>16} {'max c [mm]':>10} {'it':>4} {'sims':>5} {'wall [s]':>8} {'CPU [s]':>8} "
            f"{'RSS [MB]':>8} {'own [MB]':>8} {'driver':>6} {'KKT stat':>8}  status")


def line(r: dict, prev: float | None) -> str:
    change = "" if prev is None else f"{(r['mass_kg'] - prev) / prev * 100:+8.3f}%"
    cpu = "" if r["cpu_s"] is None else f"{r['cpu_s']:.1f}"
    rss = "" if r["peak_rss_mb"] is None else f"{r['peak_rss_mb']:.0f}"
    own = "" if r.get("own_peak_rss_mb") is None else f"{r['own_peak_rss_mb']:.0f}"
    kkt = "" if r["kkt"] is None else f"{r['kkt']:.1e}"
    return (f"{r['n']:6d} {r['variables']:4d} {r['mass_kg']:10.5f} {change:>9} "
            f"{r['link1_mm'][0]:7.2f}..{r['link1_mm'][1]:6.2f} {r['link2_mm'][0]:7.2f}..{r['link2_mm'][1]:6.2f} "
            f"{r['max_constraint_mm']:10.4f} {r['iterations']:4d} {r['simulations']:5d} {r['wall_s']:8.1f} "
            f"{cpu:>8} {rss:>8} {own:>8} {r['driver'] or '':>6} {kkt:>8}  {r['status']}{' (started from ' + r['start_from'] + ')' if r.get('start_from') else ''}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="2,10,25,50")
    ap.add_argument("--radius", type=float, default=0.05, help="filter radius (m)")
    ap.add_argument("--formulation", default="eq22")
    ap.add_argument("--solver-option", action="append", default=[])
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--reuse", action="store_true")
    ap.add_argument("--compile-from", type=int, default=250, metavar="N",
                    help="CASMBS_COMPILE=1 for meshes of at least N per link (their kernels exceed the automatic "
                         "compilation's limit; 0: never set)")
    ap.add_argument("--start-from", metavar="RESULT", default=None,
                    help="start every mesh from this result.json of a coarser (or any) mesh, its diameters "
                         "resampled linearly along each link (default: the problem's start d0)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, cases = [], []
    for n in (int(s) for s in args.sizes.split(",")):
        t0 = time.perf_counter()
        r, case = row(n, solve(n, args, out), args)
        rows.append(r)
        cases.append((f"{n} per link ({r['mass_kg']:.4f} kg)", *case))
        atomic_write_json(out / TABLE, {"radius_m": args.radius, "formulation": args.formulation,
                                         "small": args.small, "rows": rows})
        prev = rows[-2]["mass_kg"] if len(rows) > 1 else None
        print(f"[mesh] {n} per link done in {time.perf_counter() - t0:.0f} s: {line(r, prev).strip()}",
              file=sys.stderr, flush=True)
    print(header(args))
    for k, r in enumerate(rows):
        print(line(r, rows[k - 1]["mass_kg"] if k else None))
    from casmbs.report.design_plots import plot_section_profiles
    plot_section_profiles(out / "diameters.png", cases,
                          title=f"robot {args.formulation}, filter radius {args.radius:g} m")
    print(f"table: {out / TABLE}; figure: {out / 'diameters.png'}")
    return 0 if all(r["success"] for r in rows) else 3


if __name__ == "__main__":
    sys.exit(main())
