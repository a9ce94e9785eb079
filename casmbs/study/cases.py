r"""The case list of a study: start designs, sweep grids, formulations and methods.

A study is the product::

    sweep grid (name=a:b:n, one axis per --sweep)  x  starts  x  formulations  x  methods

Start designs (``starts=N``): a Latin hypercube in the design bounds with the
fixed seed :data:`LHS_SEED` (McKay, Beckman & Conover, Technometrics 21, 1979):
each variable's range [lower, upper] is cut into N equal strata, every stratum
gets one point at a uniform random position inside it, and the strata are
paired across variables by independent random permutations. Without ``starts``
every case starts from the problem's own ``design0``.

Every case has a ``key``: a SHA-256 of its inputs (the problem file's content,
``small``, the overrides, formulation, method, solver options, start design)
and the code version (:func:`code_version`), so a re-run skips exactly the
cases whose inputs and code are unchanged.
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .units import UNITS, declared_units, in_declared_unit

LHS_SEED = 20261215          # fixed: the same N gives the same start designs on every run
#: the most cases one study may hold (each sweep point is built once in the client before any case runs);
#: split a larger study into several --out folders, or raise it in Python (build_cases(max_cases=...))
MAX_CASES = 10_000
#: the table's columns (casmbs.study.table); a swept PARAMS entry may not take one of these names
RESERVED = {"key", "case", "formulation", "method", "start", "sets", "options", "status", "success", "mass_kg",
            "iterations", "dynamic_simulations", "wall_time_s", "max_constraint_mm", "kkt_stationarity", "kkt_error",
            "error", "compiled_libraries", "case_time_s", "case_cpu_s", "started_unix_s", "pid", "folder"}
_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/^0-9-]*)\s*$")


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``casmbs.__version__`` + the first 12 hex digits of a SHA-256 of every casmbs/*.py source."""
    from .. import __version__

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return f"{__version__}+{h.hexdigest()[:12]}"


def latin_hypercube(n: int, lower, upper, seed: int = LHS_SEED) -> np.ndarray:
    """(n, n_var) points: one per stratum of every variable's [lower, upper] (module docstring)."""
    lo, up = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise InputError(f"starts: must be an integer >= 1, got {n!r}")
    if lo.shape != up.shape or np.any(up <= lo):
        raise InputError(f"design bounds: every upper bound must exceed its lower bound, got {lo} .. {up}")
    rng = np.random.default_rng(seed)
    u = (np.stack([rng.permutation(n) for _ in lo], axis=1) + rng.uniform(size=(n, lo.size))) / n
    return lo + u * (up - lo)


def _number(item: str, text: str) -> tuple:
    """(number, unit text, "" for none) of a sweep end."""
    m = _NUMBER.match(text)
    if m is None or (m.group(2) and m.group(2) not in UNITS):
        raise InputError(f"--sweep {item!r}: cannot read {text!r} as a number with an optional unit "
                         f"({', '.join(UNITS)})")
    return float(m.group(1)), m.group(2)


def parse_sweep(item: str, params: dict, units: dict | None = None, max_values: int = MAX_CASES) -> tuple:
    """``name=a:b:n`` -> (name, n values from a to b): a PARAMS entry, values in its declared unit.

    ``a`` and ``b`` may carry one unit (``limit=0.5mm:3mm:11``) of the entry's quantity, its
    declared unit from ``units`` ({name: unit}, :func:`casmbs.study.units.declared_units`);
    without one they are read in the PARAMS entry's own unit, like ``--set``. More than
    ``max_values`` values are an error (before any array is made).
    """
    if "=" not in item:
        raise InputError(f"--sweep {item!r}: expected name=a:b:n")
    name, spec = (s.strip() for s in item.split("=", 1))
    if name not in params:
        raise InputError(f"--sweep {item!r}: {name!r} is not a PARAMS entry (known: {', '.join(sorted(params))})")
    default = params[name]
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        raise InputError(f"--sweep {item!r}: {name!r} is not numeric (default {default!r})")
    parts = spec.split(":")
    if len(parts) != 3:
        raise InputError(f"--sweep {item!r}: expected a:b:n (three fields), got {spec!r}")
    (a, unit_a), (b, unit_b) = _number(item, parts[0]), _number(item, parts[1])
    try:
        n = int(parts[2])
    except ValueError:
        raise InputError(f"--sweep {item!r}: the number of values must be an integer, got {parts[2]!r}") from None
    if n > max_values:
        raise InputError(f"--sweep {item!r}: {n} values, above the limit of {max_values} cases of one study")
    if unit_a != unit_b:
        raise InputError(f"--sweep {item!r}: mixed units ({unit_a or 'none'} and {unit_b or 'none'}); give both "
                         f"ends in one unit")
    declared = (units or {}).get(name)
    a, b = (in_declared_unit(item, name, v, unit_a, declared) for v in (a, b))
    if n < 1 or (n == 1 and a != b):
        raise InputError(f"--sweep {item!r}: needs n >= 1 values (n = 1 only with a = b), got {n}")
    values = np.linspace(a, b, n)
    if isinstance(default, int):
        if not np.allclose(values, np.round(values)):
            raise InputError(f"--sweep {item!r}: {name!r} is an integer, got values {values.tolist()}")
        return name, [int(round(v)) for v in values]
    return name, [float(v) for v in values]


@dataclass(frozen=True)
class Case:
    """One solve of a study. Designs in m; ``sweep`` and ``sets`` are (name, value) pairs."""

    index: int
    problem: str              # absolute path of the problem file
    small: bool
    sets: tuple               # the user's --set overrides (text)
    sweep: tuple              # this case's sweep values (PARAMS units)
    formulation: str
    method: str
    options: tuple            # --solver-option (name, text)
    start: int | None         # index of the Latin-hypercube start, None: the problem's design0
    design0: tuple            # m
    design_names: tuple
    lower: tuple              # m
    upper: tuple              # m
    key: str = ""

    def overrides(self) -> dict:
        out = dict(self.sets)
        out.update(self.sweep)
        return out

    def label(self) -> str:
        parts = [f"{self.method}/{self.formulation}"]
        parts += [f"{k}={v:g}" for k, v in self.sweep]
        if self.start is not None:
            parts.append(f"start {self.start}")
        return " ".join(parts)

    def to_dict(self) -> dict:
        return asdict(self)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def case_key(case: Case, problem_digest: str) -> str:
    """16 hex digits of a SHA-256 of the case's inputs and :func:`code_version`."""
    inputs = {"problem_sha256": problem_digest, "small": case.small,
              "overrides": sorted((k, repr(v)) for k, v in case.overrides().items()),
              "formulation": case.formulation, "method": case.method, "options": sorted(case.options),
              "design0": [repr(float(v)) for v in case.design0], "code": code_version()}
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


def load_problem(path: str, small: bool, overrides: dict):
    """(module, DesignProblem): the problem file built with its SMALL set (if ``small``), then ``overrides``."""
    from ..design.problem import build_problem, load_problem_module

    mod = load_problem_module(path)
    kw = dict(getattr(mod, "SMALL", {})) if small else {}
    kw.update(overrides)
    return mod, build_problem(mod, **kw)


def check_case_count(sweep_sizes, starts: int | None, n_formulations: int, n_methods: int,
                     limit: int = MAX_CASES) -> int:
    """The number of cases (sweep points x starts x formulations x methods); InputError above ``limit``."""
    n_points = 1
    for size in sweep_sizes:
        n_points *= int(size)
    n = n_points * (starts or 1) * n_formulations * n_methods
    if n > limit:
        raise InputError(f"study: {n} cases ({n_points} sweep points x {starts or 1} starts x {n_formulations} "
                         f"formulations x {n_methods} methods), above the limit of {limit} cases of one study "
                         "(casmbs.study.cases.MAX_CASES); split it into several studies")
    return n


def _split_list(flag: str, text: str) -> list:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise InputError(f"{flag} {text!r}: expected a comma-separated list")
    if len(set(items)) != len(items):
        raise InputError(f"{flag} {text!r}: repeated entries")
    return items


def build_cases(problem_path: str, formulations: str, methods: str, *, starts: int | None = None,
                sweeps=(), small: bool = False, sets: dict | None = None, options: dict | None = None,
                seed: int | None = None, max_cases: int = MAX_CASES) -> list:
    """The case list (module docstring); every input is checked and every problem built before it returns.

    More than ``max_cases`` cases are an error, raised before any problem is built
    (:func:`check_case_count`).

    ``formulations``, ``methods``: comma-separated; ``sweeps``: ``name=a:b:n`` strings;
    ``sets``: --set overrides (text); ``options``: --solver-option (name -> text);
    ``seed``: of the start designs (default :data:`LHS_SEED`).
    """
    from ..design.problem import load_problem_module
    from ..methods import get_method

    path = Path(problem_path).resolve()
    if not path.is_file():
        raise InputError(f"problem file {problem_path!r}: not found")
    forms, meths = _split_list("--formulation", formulations), _split_list("--method", methods)
    for m in meths:
        get_method(m)
    if starts is not None and not (isinstance(starts, int) and starts >= 1):
        raise InputError(f"--starts: must be an integer >= 1, got {starts!r}")
    sets = dict(sets or {})
    options = tuple(sorted((options or {}).items()))
    mod = load_problem_module(str(path))
    axes = []
    for item in sweeps or ():
        name, values = parse_sweep(item, mod.PARAMS, declared_units(path), max_values=max_cases)
        if name in RESERVED or name.endswith("_mm"):
            raise InputError(f"--sweep {item!r}: {name!r} would clash with a column of the study table")
        if name in sets or name in [a[0] for a in axes]:
            raise InputError(f"--sweep {item!r}: {name!r} is already given (--set or another --sweep)")
        axes.append((name, values))
    check_case_count([len(v) for _, v in axes], starts, len(forms), len(meths), max_cases)
    _, base = load_problem(str(path), small, sets)
    for f in forms:
        base.formulation(f)
    digest = _digest(path)
    cases = []
    for point in itertools.product(*[[(name, v) for v in values] for name, values in axes]):
        _, problem = load_problem(str(path), small, {**sets, **dict(point)})   # validates every grid point
        lo, up = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
        if starts is None:
            designs = [(None, problem.check_start_design(problem.design0))]
        else:
            designs = list(enumerate(latin_hypercube(starts, lo, up, LHS_SEED if seed is None else seed)))
        for (start, d0), f, m in itertools.product(designs, forms, meths):
            case = Case(len(cases), str(path), bool(small), tuple(sorted(sets.items())), tuple(point), f, m,
                        options, start, tuple(float(v) for v in d0), tuple(problem.design_names),
                        tuple(lo.tolist()), tuple(up.tolist()))
            cases.append(Case(**{**case.to_dict(), "key": case_key(case, digest)}))
    return cases
