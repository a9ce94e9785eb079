"""Design problems: a model, a time grid, design variables and response constraints.

A problem file (``problems/*.py``) exposes ``PARAMS`` (defaults with units),
``SMALL`` (overrides for fast tests), ``REFERENCE`` (published values with
tolerance and source) and ``build(**overrides) -> DesignProblem``, which solves
nothing. Methods (simulate, simultaneous, nested, EQSL) consume a DesignProblem.
"""
from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from ..errors import InputError
from ..fem.model import Model
from ..dynamics.rigid import solve_rigid
from ..dynamics.simulate import uniform_grid
from .filters import ArcFilter
from .subelements import MemberDesignMesh  # noqa: F401  (re-exported: the problem files' name)
from .formulation import ResolvedFormulation, resolve


@dataclass(frozen=True)
class Formulation:
    """Response constraint ``measure(q, t) <= limit`` at ``instants`` (s).

    ``measure`` maps CasADi (q, t) to a scalar (m); the simulation for this
    formulation runs to ``t_end``. With ``uses_design`` it is ``measure(q, t, d)``,
    ``d`` the design vector (SI, the model's declared order), for responses that
    depend on the section as well as on the motion (stresses,
    :mod:`casmbs.design.stress`); its design derivative enters the sensitivities
    and the simultaneous NLP exactly. The measure may be a column of ``k`` values (for example
    one stress per element end section): every value is constrained by ``limit`` at every
    instant (``k`` constraints per instant, instant-major); histories and reports show their
    maximum (:func:`casmbs.design.responses.measure_history`). ``groups`` names parts of such a column,
    ``((name, (row, ...)), ...)`` (for example the stress rows of each member,
    :func:`casmbs.design.stress.member_rows`), for the aggregation over each part and every instant
    (:mod:`casmbs.design.aggregation`, group ``member``). ``unit`` names the measure's unit for plots and
    viewers (``"m"``: shown in mm); by default ``"ratio"`` for a design-dependent measure (the shipped
    stress and combined formulations are ratios to their allowables, limit 1), else ``"m"``.
    """

    name: str
    description: str
    t_end: float
    instants: tuple
    measure: Callable
    limit: float
    components: tuple = ()
    uses_design: bool = False
    groups: tuple = ()
    unit: str | None = None

    @property
    def measure_unit(self) -> str:
        """The measure's unit: :attr:`unit`, else ``"ratio"`` if it uses the design, else ``"m"``."""
        return self.unit or ("ratio" if self.uses_design else "m")


@dataclass(frozen=True)
class MemberFilter:
    """A design filter along one member (:mod:`casmbs.design.filters`): the design variables
    ``variables`` (names, one per element of ``arc``, from the member's root) are the filter's
    ``x``, and the sections see ``W x`` (``arc`` an :class:`~casmbs.design.filters.ArcFilter`)."""

    variables: tuple
    arc: ArcFilter


@dataclass(frozen=True)
class Body:
    """A flexible body for the EQSL method: its ordered nodes, the first is the root."""

    name: str
    nodes: tuple
    beams: tuple


@dataclass
class DesignProblem:
    """A model, its time grid, formulations and design variables.

    Design vectors are SI (m) in the model's declared order. ``design0``,
    ``lower``, ``upper`` (SI arrays) default to the design variables' own start
    and bounds (``Model.add_design_variable``, converted from their units); where
    the problem gives them, they win. A variable declared without a unit takes
    ``design_unit`` (SI factor, mm by default) for its bounds and for the CLI.
    """

    name: str
    model: Model
    h: float
    rho_inf: float
    start: str
    design0: np.ndarray | None = None
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    formulations: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)   # name -> callable (q, t) -> scalar, CasADi
    bodies: tuple = ()
    params: dict = field(default_factory=dict)
    design_unit: float = 1e-3       # CLI designs are given in mm
    #: EQSL constraint mapping (paper Eq. 24), optional: output name -> (axis "x"|"y",
    #: ((body, node), ...)); the output equals that axis of sum over the chain of
    #: R(a0_body) u_node, u_node the node's displacement in its body's corotational frame
    eqsl_mapping: dict | None = None
    #: why ``eqsl_mapping`` may differ from the true deflections of this problem (shown by EQSL
    #: when the measured difference is not zero); empty: the mapping is meant to be exact
    eqsl_mapping_note: str = ""
    #: how to get a measure of q only for this problem (shown when a free drive meets a measure that
    #: depends on t, :func:`casmbs.methods.free_drives.check_measure`); empty: no hint
    free_drive_hint: str = ""
    #: design filters (:class:`MemberFilter`): the sections see ``W d`` (:meth:`filter_matrix`), so that
    #: every method and every gradient (the chain rule through ``W``) works on the filtered design
    filters: tuple = ()     # MemberFilter or MemberDesignMesh objects
    #: the rigid reference, optional: ``rigid_reference(t_grid) -> RigidMotion`` (a ``RigidMotion3D`` for a
    #: spatial model) on the model's own nodes, for a mechanism whose own joints have no rigid motion (the
    #: tilted spatial four-bar's RSUR twin); None: ``solve_rigid(model, t_grid)``. :meth:`rigid_motion` uses it
    rigid_reference: Callable | None = None
    #: the section problem, optional, for a design mesh finer than the beams (:class:`MemberDesignMesh`):
    #: ``section_problem() -> DesignProblem`` of the same beams with one variable per beam section and no
    #: filter, so that every response is the section problem's at ``p = C d`` (:meth:`section_space`; the
    #: nested method simulates and differentiates there, :mod:`casmbs.design.subelements`); None: the problem's own
    section_problem: Callable | None = None

    def __post_init__(self) -> None:
        variables = list(self.model.design_variables.values())
        for var in variables:
            var.validate()
        for key, attr in (("design0", "start"), ("lower", "lower"), ("upper", "upper")):
            given = getattr(self, key)
            if given is None:
                vals = []
                for var, f in zip(variables, self.unit_factors):
                    x = getattr(var, attr)
                    if x is None:
                        raise InputError(f"design variable {var.name!r}: no {attr} value (give {attr}= in "
                                         f"add_design_variable or {key}= in the problem)")
                    vals.append(x * f)
                given = np.array(vals, dtype=float)
            else:
                given = np.asarray(given, dtype=float)
                if given.shape != (len(variables),):
                    raise InputError(f"problem {self.name!r}: {key} has {given.size} values, expected "
                                     f"{len(variables)} ({', '.join(self.design_names)})")
            setattr(self, key, given)
        for name, a, b in zip(self.design_names, self.lower, self.upper):
            if not (np.isfinite(a) and np.isfinite(b) and 0 < a < b):
                raise InputError(f"design variable {name!r}: bounds must satisfy 0 < lower < upper, got "
                                 f"[{a:g}, {b:g}] m")
        if self.filters:
            self.model.design_map = self.section_map()
        self.model.check_bounds(self.lower, self.upper)

    def section_map(self):
        """The map the sections see (``Model.design_map``; n_design, n_design, ``scipy.sparse.csr_matrix``) of
        :attr:`filters`: each :class:`MemberFilter`'s block at its variables; a :class:`MemberDesignMesh`'s rows
        at its slots (the other variables of its mesh keep identity rows: no beam sees them but through the
        slots); the identity elsewhere; None without filters (or with radius-0 :class:`MemberFilter` objects
        only). A variable named by no filter or by two, or a size mismatch, is an InputError."""
        return self._assemble_map(approximations=False)

    def filter_matrix(self):
        """``W`` (n_design, n_design, ``scipy.sparse.csr_matrix``), square and invertible, through which every
        function of the problem sees the design (MMA's filtered approximations, :mod:`casmbs.optim.mma_mapped`):
        :meth:`section_map` but at a :class:`MemberDesignMesh`'s other variables, whose rows are their departure
        from the line through the slots' values (:meth:`MemberDesignMesh.approximation_blocks`; with identity
        rows there MMA's design was a comb of period K, :mod:`casmbs.design.subelements`). None without filters."""
        return self._assemble_map(approximations=True)

    def section_space(self):
        """The :class:`~casmbs.design.subelements.SectionSpace` of :attr:`section_problem` (built once: its
        problem and ``C``, the beams' sections ``p = C d``), or None without one."""
        if self.section_problem is None:
            return None
        cached = getattr(self, "_section_space", None)
        if cached is None:
            from .subelements import section_space
            cached = section_space(self, self.section_problem())
            self._section_space = cached
        return cached

    def _assemble_map(self, approximations: bool):
        if not self.filters:
            return None
        index = {n: i for i, n in enumerate(self.design_names)}
        n = len(index)
        seen, rows, cols, vals, identity = set(), [], [], [], True
        for f in self.filters:
            if not isinstance(f, (MemberFilter, MemberDesignMesh)):
                raise InputError(f"problem {self.name!r}: filters must be MemberFilter or MemberDesignMesh objects, "
                                 f"got {f!r}")
            name = f.arc.name if isinstance(f, MemberFilter) else f.name
            self._check_filter_variables(f, name, index, seen)
            if isinstance(f, MemberFilter):
                idx = np.array([index[v] for v in f.variables])
                B = f.arc.matrix().tocoo()
                rows.append(idx[B.row]), cols.append(idx[B.col]), vals.append(B.data)
                identity = identity and f.arc.radius == 0
            else:
                r, c, v = f.approximation_blocks(index) if approximations else f.blocks(index)
                rows.append(r), cols.append(c), vals.append(v)
                identity = False
        if identity:
            return None
        kept = set(int(i) for r in rows for i in r)
        free = np.array(sorted(set(range(n)) - kept), dtype=int)
        rows.append(free), cols.append(free), vals.append(np.ones(free.size))
        import scipy.sparse as sp              # lazy: scipy's import is a third of the CLI's start-up
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))

    def _check_filter_variables(self, f, name: str, index: dict, seen: set) -> None:
        if isinstance(f, MemberFilter) and len(f.variables) != f.arc.size:
            raise InputError(f"filter of member {name!r}: {len(f.variables)} design variables for "
                             f"{f.arc.size} filter elements")
        if isinstance(f, MemberDesignMesh):
            if f.matrix.shape != (len(f.slots), len(f.variables)):
                raise InputError(f"design mesh of member {name!r}: a map of shape {f.matrix.shape} for "
                                 f"{len(f.slots)} slots and {len(f.variables)} design variables")
            stray = [v for v in f.slots if v not in f.variables]
            if stray:
                raise InputError(f"design mesh of member {name!r}: slot {stray[0]!r} is not one of its variables")
            K = len(f.variables) // max(len(f.slots), 1)
            if len(f.slots) * K != len(f.variables) or tuple(f.slots) != tuple(f.variables[::K]):
                raise InputError(f"design mesh of member {name!r}: the slots must be every K-th design variable "
                                 f"from the first ({len(f.slots)} slots for {len(f.variables)} variables)")
        for v in f.variables:
            if v not in index:
                raise InputError(f"filter of member {name!r}: unknown design variable {v!r}")
            if v in seen:
                raise InputError(f"filter of member {name!r}: design variable {v!r} is in two filters")
            seen.add(v)

    def physical_design(self, design) -> np.ndarray:
        """The values the sections see (SI, declared order): ``W d`` with the :attr:`filters`, else ``d``; with a
        :class:`MemberDesignMesh` each of its variables takes its beam's value (the variables in order, the
        same number per slot)."""
        d = np.asarray(design, dtype=float)
        W = self.model.design_map
        if W is None:
            return d.copy()
        p = np.asarray(W @ d).ravel()
        index = {n: i for i, n in enumerate(self.design_names)}
        for f in self.filters:
            if isinstance(f, MemberDesignMesh):
                K = len(f.variables) // len(f.slots)
                rows = np.array([index[v] for v in f.slots])
                p[[index[v] for v in f.variables]] = np.repeat(p[rows], K)
        return p

    @property
    def design_names(self) -> list:
        return list(self.model.design_names)

    @property
    def unit_factors(self) -> np.ndarray:
        """Per design variable, value_SI / value in its unit."""
        return np.array([v.to_si(self.design_unit) for v in self.model.design_variables.values()], dtype=float)

    @property
    def units(self) -> list:
        """Per design variable, its unit's name (the problem's :attr:`design_unit_name` if it has none)."""
        out = []
        for v in self.model.design_variables.values():
            if v.unit is not None:
                out.append(v.unit)
            elif v.factor is not None:
                out.append(f"x {v.factor:g} SI")
            else:
                out.append(self.design_unit_name)
        return out

    @property
    def design_scale(self) -> np.ndarray:
        """Per design variable, a typical magnitude (SI): its ``scale``, else its upper bound."""
        return np.array([u if v.scale is None else v.scale * f for v, f, u in
                         zip(self.model.design_variables.values(), self.unit_factors, self.upper)], dtype=float)

    def to_user(self, design) -> dict:
        """{name: value in its unit} of a design vector (SI)."""
        inv = 1.0 / self.unit_factors
        return {n: float(x) * float(k) for n, x, k in zip(self.design_names, np.asarray(design, float), inv)}

    def from_user(self, values) -> np.ndarray:
        """A design vector (SI) from values in the variables' units: a sequence in declared order."""
        return np.asarray(values, dtype=float) * self.unit_factors

    def formulation(self, name: str) -> Formulation:
        """The formulation ``name`` (a resolved one: its Formulation, no lookup)."""
        if isinstance(name, ResolvedFormulation):
            return name.formulation
        if name not in self.formulations:
            raise InputError(f"formulation: unknown {name!r}, expected one of {sorted(self.formulations)}")
        return self.formulations[name]

    def resolve(self, name, t_grid=None) -> ResolvedFormulation:
        """The formulation ``name`` resolved once on ``t_grid`` (default: its horizon's grid), to pass down
        instead of its name (:mod:`casmbs.design.formulation`)."""
        return resolve(self, name, t_grid)

    def time_grid(self, t_end: float) -> np.ndarray:
        return uniform_grid(self.h, t_end)

    def rigid_motion(self, t_grid):
        """The rigid reference on ``t_grid`` (s): :attr:`rigid_reference` where the problem gives one, else the
        rigid motion of the model's own joints and drives (:func:`casmbs.dynamics.rigid.solve_rigid`). The
        system-level EQSL and the drawings of ``simulate``, ``report`` and ``animate`` take it from here.
        A given reference on other nodes, or on another grid, is an InputError naming the problem."""
        t = np.asarray(t_grid, dtype=float)
        if self.rigid_reference is None:
            return solve_rigid(self.model, t)
        rig = self.rigid_reference(t)
        ours, theirs = list(self.model.nodes), list(getattr(getattr(rig, "model", None), "nodes", None) or ())
        if ours != theirs:
            missing = [n for n in ours if n not in theirs]
            raise InputError(f"problem {self.name!r}: rigid_reference gives a motion of other nodes than the model's "
                             f"(missing {missing[:4] or 'none'}, {len(theirs)} nodes against {len(ours)})")
        rt = np.asarray(getattr(rig, "t", ()), dtype=float)
        if rt.shape != t.shape or np.max(np.abs(rt - t), initial=0.0) > 1e-9:
            raise InputError(f"problem {self.name!r}: rigid_reference gives {rt.size} instants, not the "
                             f"{t.size} instants of the grid asked for ({t[0]:g} to {t[-1]:g} s)")
        return rig

    def check_design(self, design, sections: bool = False) -> np.ndarray:
        """Validate a design vector (SI): one positive value per design variable; with
        ``sections``, every beam's section at it (:meth:`Model.check_design`)."""
        return self.model.check_design(design, sections=sections)

    def check_start_design(self, design) -> np.ndarray:
        """A start design (SI) for an optimizer: :meth:`check_design` with the sections, inside the bounds."""
        d = self.check_design(design)
        lo, up = np.asarray(self.lower, dtype=float), np.asarray(self.upper, dtype=float)
        for name, val, a, b, u, unit in zip(self.design_names, d, lo, up, self.unit_factors, self.units):
            if not a <= val <= b:
                raise InputError(f"start design {name!r}: {val / u:g} {unit} is outside its bounds "
                                 f"[{a / u:g}, {b / u:g}] {unit}")
        return self.check_design(d, sections=True)

    @property
    def design_unit_name(self) -> str:
        return {1e-3: "mm", 1.0: "m"}.get(self.design_unit, f"x {self.design_unit:g} m")

    def output_function(self, names=None) -> ca.Function:
        """``outputs(q, t) -> [y_1; ...]`` for the named outputs (all by default)."""
        names = list(self.outputs) if names is None else list(names)
        q, t = ca.SX.sym("q", self.model.n_dof), ca.SX.sym("t")
        return ca.Function("outputs", [q, t], [ca.vertcat(*[self.outputs[k](q, t) for k in names])], ["q", "t"], ["y"])

    def measure_function(self, formulation: str) -> ca.Function:
        """``measure(q, t, d) -> c`` of a formulation (its name, the Formulation, or resolved: built once
        there); ``d`` (SI) is unused unless it ``uses_design``."""
        if isinstance(formulation, ResolvedFormulation):
            return formulation.measure_function()
        f = formulation if isinstance(formulation, Formulation) else self.formulation(formulation)
        q, t, d = ca.SX.sym("q", self.model.n_dof), ca.SX.sym("t"), ca.SX.sym("d", len(self.model.design_names))
        c = f.measure(q, t, d) if f.uses_design else f.measure(q, t)
        if c.size2() != 1:
            raise InputError(f"formulation {f.name!r}: its measure must be a scalar or a column, got shape {c.shape}")
        return ca.Function(f"measure_{f.name}", [q, t, d], [c], ["q", "t", "d"], ["c"])

    def measure_size(self, formulation: str) -> int:
        """Values of the formulation's measure per instant (1 for a scalar measure)."""
        return int(self.measure_function(formulation).size1_out(0))


def check_time_grid(p: dict, end_keys=("t_end",)) -> None:
    """Problem-file check of ``PARAMS`` ``p``: every horizon ``p[key]`` (s) a whole number of ``p["h"]``
    and of ``p["output_dt"]``, and ``output_dt`` a whole number of ``h``; InputError naming the option."""
    for key in end_keys:
        for name in ("h", "output_dt"):
            n = p[key] / p[name]
            if abs(n - round(n)) > 1e-6:
                raise InputError(f"option {key!r}: {p[key]!r} s is not a whole number of {name} = {p[name]!r} s")
    n = p["output_dt"] / p["h"]
    if abs(n - round(n)) > 1e-6:
        raise InputError(f"option 'output_dt': {p['output_dt']!r} s is not a whole number of h = {p['h']!r} s")


def parse_overrides(params: dict, overrides: dict) -> dict:
    """Merge overrides into defaults; unknown names, wrong types and non-finite numbers are errors."""
    out = dict(params)
    for key, val in overrides.items():
        if key not in params:
            raise InputError(f"option {key!r}: unknown (known: {', '.join(sorted(params))})")
        default = params[key]
        if isinstance(val, str) and not isinstance(default, str):
            val = _coerce(key, val, default)
        if isinstance(val, float) and not np.isfinite(val):
            raise InputError(f"option {key!r}: must be a finite number, got {overrides[key]!r}")
        out[key] = val
    return out


def _coerce(key: str, text: str, default):
    try:
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float) or default is None:
            return float(text)
        if isinstance(default, (list, tuple)):
            return type(default)(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"option {key!r}: cannot read {text!r} as {type(default).__name__}") from None
    return text


def load_problem_module(path: str):
    """Import a problem file by path; it must define build() and PARAMS.

    A file that cannot be imported (a syntax error, or any exception at import) is an
    InputError ``problem file 'F': line N: <error>`` (N: the line of the file where it
    failed); the original exception is its ``__cause__``.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"problem file {path!r}: not found")
    if p.suffix != ".py":
        raise InputError(f"problem file {path!r}: expected a Python file whose name ends in .py")
    spec = importlib.util.spec_from_file_location(f"casmbs_problem_{p.stem}", p)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
    except InputError:
        sys.modules.pop(spec.name, None)
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of the user's file becomes a message
        sys.modules.pop(spec.name, None)
        raise problem_file_error(path, exc) from exc
    for attr in ("build", "PARAMS"):
        if not hasattr(mod, attr):
            raise InputError(f"problem file {path!r}: defines no {attr}")
    mod.__casmbs_path__ = str(path)
    return mod


def build_problem(mod, **overrides) -> "DesignProblem":
    """``mod.build(**overrides)``; an exception other than InputError becomes ``problem file 'F': line N: ...``,
    and so does a result that is not a :class:`DesignProblem`."""
    path = getattr(mod, "__casmbs_path__", mod.__file__)
    try:
        problem = mod.build(**overrides)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise problem_file_error(path, exc) from exc
    if not isinstance(problem, DesignProblem):
        raise InputError(f"problem file {path!r}: build() returned {type(problem).__name__} {_short_repr(problem)}, "
                         f"expected a casmbs DesignProblem")
    return problem


def _short_repr(value, width: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


def problem_file_error(path: str, exc: BaseException) -> InputError:
    """``problem file 'F': line N: <ExceptionType>: <message>``, N the deepest line of F in the traceback."""
    target = Path(path).resolve()
    line = None
    if isinstance(exc, SyntaxError) and exc.filename and Path(exc.filename).resolve() == target:
        line = exc.lineno
    else:
        import traceback

        for frame in traceback.extract_tb(exc.__traceback__):
            if frame.filename and Path(frame.filename).resolve() == target:
                line = frame.lineno
    if isinstance(exc, SyntaxError):
        text = f"SyntaxError: {exc.msg}"
        if exc.filename and Path(exc.filename).resolve() != target:
            text += f" (in {exc.filename}, line {exc.lineno})"
    else:
        text = f"{exc.__class__.__name__}: {exc}"
    where = f"line {line}: " if line is not None else ""
    return InputError(f"problem file {path!r}: {where}{text}")
