"""The before/after table of issue 24 (the redesign): the benchmarks run on a baseline commit and on this tree.

    python scripts/bench_redesign.py                          # all four, 3 pairs each
    python scripts/bench_redesign.py --only simulate,nested   # a subset
    python scripts/bench_redesign.py --baseline 2f94d3a --pairs 5 --json runs/redesign.json

Issue 24's constraint: "every benchmark of scripts/ runs as fast as before or faster (show the before/after
table for bench_simulate, bench_nested, bench_simultaneous --cases shipped, the report)". Each bench runs in
a subprocess, once from a temporary ``git worktree add --detach`` of the baseline (before) and once from
this tree (after), interleaved (before, after, before, after, ...: a change of the machine's load hits
both), each tree with its own compile cache (``CASMBS_CACHE``), warmed by one untimed run of every bench
first, so that no timed run compiles. Printed: per bench, the median of the timed runs of each figure the
bench prints (parsed from its output), the whole run's wall and CPU time (the subprocess and its children,
``RUSAGE_CHILDREN``: the steadier of the two on a loaded machine), the ratio after / before (below 1:
faster after) and, as the noise, the smallest and largest ratio of one pair (the i-th run of each tree).
Exit status 1 if a run failed (its stderr's tail is printed).

The runs are kept short (the issue asks for the comparison, not the absolute figures; the figures of
record are the benches' own):

- ``simulate``: ``bench_simulate.py --repeat 3 --no-sensitivities --no-scaling``, Exudyn hidden from it
  (its models are the same on both trees; ``--with-exudyn`` keeps them);
- ``nested``: ``bench_nested.py --small --repeat 3 --rounds 1`` (the SMALL robot, nested and nested-fd);
- ``simultaneous``: ``bench_simultaneous.py --cases shipped --rounds 1`` (full grids: the longest, minutes);
- ``report``: ``casmbs report --small --no-checks --out TMP`` (its wall time): after the redesign it also
  solves the FFR rows (``--formalism both``, the default since the FFR counterpart came), cases the baseline
  does not have;
- ``report-same``: the same command with ``--formalism nonlinear`` on the after tree: the baseline's cases only
  (not in the default ``--only``).

The baseline (``--baseline``, default :data:`BASELINE`) is f8b689f ("README: the suite and .ci/run timed in
a fresh clone (694 passed, ...)"), the last commit on main before the first commit of the redesign: the
first issue-24 commits, 74601dd (``optim/qp``, branch h-optim24) and 133dab9 (public helpers, branch
h-imports24), both branch from it; h-redesign (from 2f94d3a) and h-redesign2 came after them. There
``casmbs/methods/transcription.py`` has 796 lines: the 615-line tree the issue was filed against is
c74be91, before the merge of h-joints (bc2f802: nonlinear joints as NLP rows, +156 lines of transcription),
a feature rather than the redesign, whose cost a baseline of c74be91 would count as the redesign's. Other
baselines: ``--baseline 2f94d3a`` (the parent of h-redesign's first commit), ``--baseline c74be91``.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the last commit on main before the redesign's first commit (module docstring)
BASELINE = "f8b689f61d353166be78c5105d17ef7c181ff480"
NUMBER = r"([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"
#: a row of bench_simultaneous's table: problem, formulation, method (the key), steps, iterations, wall s, CPU s
SIMULTANEOUS_ROW = rf"^\s*(?P<key>\S+\s+\S+\s+(?:simultaneous\S*|nested\S*))\s+\d+\s+\d+\s+{NUMBER}\s+{NUMBER}"


@dataclass(frozen=True)
class Bench:
    """One benchmark: its command (``{python}`` and ``{out}`` filled in per run, relative to the tree) and
    the figures parsed from its output, ``(label, pattern)`` with one number per match of ``pattern``;
    a pattern with a ``key`` group gives one figure per key (e.g. per method)."""
    name: str
    argv: tuple
    figures: tuple = ()
    env: dict = field(default_factory=dict)
    #: appended to ``argv`` on the after tree only (options the baseline does not know)
    after_argv: tuple = ()


BENCHES = {
    "simulate": Bench("simulate", ("{python}", "scripts/bench_simulate.py", "--repeat", "3", "--no-sensitivities",
                                   "--no-scaling"), (
        ("VM run s", rf"casmbs VM\s*: build {NUMBER} s, run {NUMBER} s", 2),
        ("VM build s", rf"casmbs VM\s*: build {NUMBER} s", 1),
        ("{key} build s", rf"casmbs (?P<key>newton \(old\)|chord \(new\))\s*: build {NUMBER} s", 1),
        ("{key} run s", rf"casmbs (?P<key>newton \(old\)|chord \(new\))\s*: build .*?, run {NUMBER} s", 1),
        ("{key} run CPU s", rf"casmbs (?P<key>newton \(old\)|chord \(new\))\s*: build .*?, CPU {NUMBER} s", 1),
    )),
    "nested": Bench("nested", ("{python}", "scripts/bench_nested.py", "--small", "--repeat", "3", "--rounds", "1"), (
        ("build s", rf"; build {NUMBER} s", 1),
        ("one simulation ms", rf"one simulation\s+{NUMBER} ms", 1),
        ("forward sensitivities ms", rf"forward sensitivities\s+{NUMBER} ms", 1),
        ("adjoint sensitivities ms", rf"adjoint sensitivities\s+{NUMBER} ms", 1),
        ("{key} solve wall s", rf"^\s*(?P<key>nested|nested-fd|simultaneous|eqsl)\s+{NUMBER}\s+{NUMBER}\s+\d+", 1),
        ("{key} solve CPU s", rf"^\s*(?P<key>nested|nested-fd|simultaneous|eqsl)\s+{NUMBER}\s+{NUMBER}\s+\d+", 2),
    )),
    "simultaneous": Bench("simultaneous", ("{python}", "scripts/bench_simultaneous.py", "--cases", "shipped",
                                           "--rounds", "1"), (
        ("{key} wall s", SIMULTANEOUS_ROW, 1),
        ("{key} CPU s", SIMULTANEOUS_ROW, 2),
    )),
    "report": Bench("report", ("{python}", "-m", "casmbs.cli", "report", "--small", "--no-checks", "--out", "{out}")),
    "report-same": Bench("report-same", ("{python}", "-m", "casmbs.cli", "report", "--small", "--no-checks", "--out",
                                         "{out}"), after_argv=("--formalism", "nonlinear")),
}


def parse_figures(bench: Bench, text: str) -> dict:
    """{label: value} of the figures ``bench`` prints in ``text`` (a figure not printed is absent)."""
    out = {}
    for label, pattern, group in bench.figures:
        for m in re.finditer(pattern, text, flags=re.MULTILINE):
            key_index = m.re.groupindex.get("key")
            key = " ".join(m.group("key").split()) if key_index else ""
            numbers = [m.group(i) for i in range(1, m.re.groups + 1) if i != key_index]
            out[label.format(key=key)] = float(numbers[group - 1])
    return out


@dataclass
class Tree:
    """A source tree to run the benches from, with its own compile cache."""
    label: str
    path: Path
    revision: str
    cache: Path


def run_once(bench: Bench, tree: Tree, hide_exudyn: Path | None, timeout: float) -> dict:
    """One run of ``bench`` from ``tree``: {figures, wall_s, cpu_s, returncode, stderr_tail}."""
    out_dir = Path(tempfile.mkdtemp(prefix=f"bench_redesign_{bench.name}_"))
    argv = [a.format(python=sys.executable, out=str(out_dir / "out"))
            for a in bench.argv + (bench.after_argv if tree.label == "after" else ())]
    pythonpath = [str(tree.path)] + ([str(hide_exudyn)] if hide_exudyn and bench.name == "simulate" else [])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(pythonpath), "CASMBS_CACHE": str(tree.cache),
           "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
           "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1"), **bench.env}
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(argv, cwd=tree.path, env=env, capture_output=True, text=True, timeout=timeout)
        rc, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, stdout, stderr = -1, exc.stdout or "", f"timed out after {timeout:g} s"
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    shutil.rmtree(out_dir, ignore_errors=True)
    stdout = stdout.decode() if isinstance(stdout, bytes) else stdout
    return {"figures": parse_figures(bench, stdout), "wall_s": wall,
            "cpu_s": (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime), "returncode": rc,
            "stderr_tail": "\n".join(stderr.strip().splitlines()[-8:])}


def hidden_exudyn() -> Path:
    """A folder whose ``exudyn`` package raises ImportError: put first on PYTHONPATH, the bench skips Exudyn."""
    folder = Path(tempfile.mkdtemp(prefix="bench_redesign_noexudyn_"))
    (folder / "exudyn").mkdir()
    (folder / "exudyn" / "__init__.py").write_text('raise ImportError("hidden by scripts/bench_redesign.py")\n')
    return folder


def add_worktree(revision: str) -> Path:
    path = Path(tempfile.mkdtemp(prefix="bench_redesign_baseline_"))
    path.rmdir()
    subprocess.run(["git", "worktree", "add", "--detach", str(path), revision], cwd=ROOT, check=True,
                   capture_output=True, text=True)
    return path


def remove_worktree(path: Path) -> None:
    subprocess.run(["git", "worktree", "remove", "--force", str(path)], cwd=ROOT, capture_output=True, text=True)
    shutil.rmtree(path, ignore_errors=True)


def revision_of(path: Path, rev: str = "HEAD") -> str:
    text = subprocess.run(["git", "rev-parse", "--short", rev], cwd=path, capture_output=True, text=True).stdout
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=path,
                           capture_output=True, text=True).stdout.strip()
    return text.strip() + (" + uncommitted changes" if dirty else "")


def measure(benches: list, trees: tuple, pairs: int, warmup: bool, hide: Path | None, timeout: float,
            progress=print) -> dict:
    """{bench: {tree label: [runs]}}: per bench, the warm-up runs (untimed), then ``pairs`` interleaved pairs."""
    runs = {}
    for bench in benches:
        runs[bench.name] = {t.label: [] for t in trees}
        if warmup:
            for tree in trees:
                progress(f"{bench.name}: warming the cache of {tree.label} ({tree.revision})")
                r = run_once(bench, tree, hide, timeout)
                if r["returncode"] != 0:
                    runs[bench.name][tree.label].append(r)
        for i in range(pairs):
            for tree in trees:
                r = run_once(bench, tree, hide, timeout)
                progress(f"{bench.name} pair {i + 1}/{pairs} {tree.label}: {r['wall_s']:.1f} s wall, "
                         f"{r['cpu_s']:.1f} s CPU" + ("" if r["returncode"] == 0 else f", FAILED ({r['returncode']})"))
                runs[bench.name][tree.label].append(r)
    return runs


def table(runs: dict, trees: tuple) -> tuple[list, bool]:
    """(Markdown lines, any failure): per bench and figure, the medians before and after and their ratio."""
    before, after = (t.label for t in trees)
    lines = [f"| bench | figure | {before} (median) | {after} (median) | after / before | pairs' ratios (min-max) |",
             "| --- | --- | --- | --- | --- | --- |"]
    failed = False
    for name, per_tree in runs.items():
        ok = {label: [r for r in rs if r["returncode"] == 0] for label, rs in per_tree.items()}
        for label, rs in per_tree.items():
            for r in rs:
                if r["returncode"] != 0:
                    failed = True
                    lines.append(f"| {name} | FAILED on {label} (exit {r['returncode']}) | "
                                 f"{r['stderr_tail'].splitlines()[-1] if r['stderr_tail'] else ''} | | |")
        figures = ["run wall s", "run CPU s"] + sorted({k for rs in ok.values() for r in rs for k in r["figures"]})
        for fig in figures:
            med, per = {}, {}
            for label, rs in ok.items():
                vals = [r["wall_s"] if fig == "run wall s" else r["cpu_s"] if fig == "run CPU s"
                        else r["figures"].get(fig) for r in rs]
                per[label] = vals
                vals = [v for v in vals if v is not None]
                med[label] = statistics.median(vals) if vals else None
            b, a = med.get(before), med.get(after)
            ratio = f"{a / b:.2f}" if a is not None and b else "-"
            lines.append(f"| {name} | {fig} | {'-' if b is None else f'{b:.4g}'} | {'-' if a is None else f'{a:.4g}'} "
                         f"| {ratio} | {_pair_spread(per.get(before, []), per.get(after, []))} |")
    return lines, failed


def _pair_spread(before: list, after: list) -> str:
    """``min-max`` of the ratios after / before pair by pair (the i-th timed run of each tree): the noise."""
    r = [a / b for b, a in zip(before, after) if a is not None and b]
    return f"{min(r):.2f}-{max(r):.2f}" if len(before) == len(after) and r else "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default=BASELINE, help="git revision of 'before' (default: see the docstring)")
    ap.add_argument("--only", default="simulate,nested,simultaneous,report",
                    help=f"comma-separated subset of {', '.join(BENCHES)} (default: all but report-same)")
    ap.add_argument("--pairs", type=int, default=3, help="timed before/after pairs per bench (median), default 3")
    ap.add_argument("--no-warmup", action="store_true", help="no untimed warm-up run (the caches are warm already)")
    ap.add_argument("--with-exudyn", action="store_true", help="bench_simulate runs its Exudyn models too")
    ap.add_argument("--cache-root", default=None, help="folder of the two compile caches (default: a new temporary "
                                                       "one); give the same to reuse warmed caches")
    ap.add_argument("--timeout", type=float, default=7200.0, help="seconds per run at most")
    ap.add_argument("--json", default=None, help="write every run's figures to this file")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in BENCHES]
    if unknown or not names:
        ap.error(f"--only {args.only!r}: unknown {unknown or 'empty list'} (known: {', '.join(BENCHES)})")
    if args.pairs < 1:
        ap.error(f"--pairs: must be >= 1, got {args.pairs}")
    known = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{args.baseline}^{{commit}}"], cwd=ROOT,
                           capture_output=True, text=True)
    if known.returncode != 0:
        ap.error(f"--baseline {args.baseline!r}: not a commit of this repository")
    cache_root = Path(args.cache_root or tempfile.mkdtemp(prefix="bench_redesign_cache_"))
    hide = None if args.with_exudyn else hidden_exudyn()
    base_path = add_worktree(args.baseline)
    try:
        trees = (Tree("before", base_path, revision_of(base_path), cache_root / "before"),
                 Tree("after", ROOT, revision_of(ROOT), cache_root / "after"))
        print(f"before: {trees[0].revision} (worktree {base_path}); after: {trees[1].revision} ({ROOT}); "
              f"caches under {cache_root}", flush=True)
        runs = measure([BENCHES[n] for n in names], trees, args.pairs, not args.no_warmup, hide, args.timeout,
                       progress=lambda msg: print(msg, flush=True))
    finally:
        remove_worktree(base_path)
        if hide is not None:
            shutil.rmtree(hide, ignore_errors=True)
    lines, failed = table(runs, trees)
    print(f"\nbefore = {trees[0].revision}, after = {trees[1].revision}; medians of {args.pairs} interleaved runs "
          f"each; after / before < 1: faster after\n")
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps({"before": trees[0].revision, "after": trees[1].revision,
                                               "pairs": args.pairs, "runs": runs}, indent=1))
    for name, per_tree in runs.items():
        for label, rs in per_tree.items():
            for r in rs:
                if r["returncode"] != 0:
                    print(f"\n{name} on {label} failed (exit {r['returncode']}):\n{r['stderr_tail']}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
