"""Import hygiene of the casmbs package (issue 24, item 5), read from the source with :mod:`ast`.

Three checks over every module of ``casmbs/``, counting module-level and function-local imports alike:

- no module imports a private name (``from .x import _name``, or ``x._name`` on an imported casmbs module)
  of another module: a helper shared across modules is public, or lives in the lower module;
- no import cycles among casmbs modules (a function-local import does not remove a cycle, it only hides it);
- no import goes up the layer order :data:`LAYERS` (docs/architecture.md, "Layers").

Function-local imports of third-party packages are allowed only for the optional or heavy dependencies of
:data:`LAZY_THIRD_PARTY`; a function-local import of a casmbs module is a lazy load (the CLI starts fast,
a method is imported when asked for), never a way around a cycle, since the cycle check counts it.

The allowlists name the files that other engineers own this session (issue 24, items 2 and 5); their work
shrinks them.
"""
from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "casmbs"

#: The layer order, lowest first: a module may import from its own layer and those before it.
#: ``results`` (the plain-file records every method returns: ``OptimizationResult``, atomic writes) imports
#: only ``errors``, so it sits in the base layer, below the methods that return it. ``report`` and ``study``
#: share a layer: a study runs solve jobs, and the study page of the report reads the study's cases.
#: The top-level ``kinematics``, ``model``, ``problem`` and ``sections`` are compatibility re-exports for
#: problem files (nothing in casmbs imports them), so they sit at the top.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("casmbs", "casmbs.errors", "casmbs.quiet", "casmbs.interrupts", "casmbs.codegen", "casmbs.results"),
    ("casmbs.fem",),
    ("casmbs.dynamics",),
    ("casmbs.design",),
    ("casmbs.optim",),
    ("casmbs.methods",),
    ("casmbs.report", "casmbs.study"),
    ("casmbs.cli", "casmbs.cli_commands"),
    ("casmbs.kinematics", "casmbs.model", "casmbs.problem", "casmbs.sections"),
)

#: Third-party packages a function may import locally: the optional extras (plots, the viewer, animations,
#: studies on Dask) and heavy imports kept off a light module's import (casadi for results.py's versions and
#: methods/options.py's Ipopt check, numpy in fem/model.py and study/run.py).
LAZY_THIRD_PARTY = frozenset({"matplotlib", "plotly", "imageio_ffmpeg", "dask", "distributed", "pandas",
                              "casadi", "numpy", "scipy"})

#: Loaded when a spatial model comes (:func:`casmbs.fem.assembly.assemble`, :func:`casmbs.dynamics.rigid.solve_rigid`
#: import them then), never by the module-level imports of :data:`PLANAR_ENTRY_POINTS`: a planar solve does not
#: pay for them (about 45 ms of CPU per process, issue 24's benches start one per solve).
SPATIAL_MODULES = frozenset({"casmbs.fem.model3d", "casmbs.fem.assembly3d", "casmbs.fem.joints3d", "casmbs.fem.loads3d",
                             "casmbs.fem.rigid_body3d", "casmbs.dynamics.rigid3d",
                             "casmbs.fem.beam3d", "casmbs.fem.rotation_maps"})
#: Loaded when an option asks for them (a function-local import at the option's use), never by the module-level
#: imports of :data:`PLANAR_ENTRY_POINTS`: the nested method's checkpointed adjoint (``checkpointing``)
OPTIONAL_MODULES = frozenset({"casmbs.design.checkpointed_adjoint"})
#: Loaded with the first floating-frame body (:func:`casmbs.fem.assembly.assemble`, ``Model.add_ffr_body``,
#: the nested method's following basis import them then), never by the module-level imports of
#: :data:`PLANAR_ENTRY_POINTS`: a model of beams does not pay for the modal reduction
FFR_MODULES = frozenset({"casmbs.fem.ffr", "casmbs.fem.modal_reduction", "casmbs.fem.frame2d",
                         "casmbs.design.basis_following", "casmbs.design.adjoint_ffr"})
PLANAR_ENTRY_POINTS = ("casmbs.cli", "casmbs.design.problem", "casmbs.design.sensitivities", "casmbs.methods.nested",
                       "casmbs.methods.simultaneous", "casmbs.report.solve_job")

#: (importer, imported module, private name): left to the engineers who own these files this session.
PRIVATE_ALLOWED: frozenset = frozenset()

#: Module sets within which import cycles are left to the engineers who own those files this session: a
#: cycle (strongly connected component) is allowed when all its modules are in one of these sets.
CYCLES_ALLOWED: frozenset = frozenset()


def _allowed_cycle(component: frozenset[str]) -> bool:
    return any(component <= allowed for allowed in CYCLES_ALLOWED)


@dataclass(frozen=True)
class Import:
    """One imported name: ``module`` (a casmbs module, or a third-party top-level package), ``name``
    (the name taken from it, or None for a whole module), ``local`` (inside a function), ``line``."""
    importer: str
    module: str
    name: str | None
    local: bool
    line: int


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(importer: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute name of ``from <level dots><module> import ...`` inside ``importer``."""
    if node.level == 0:
        return node.module or ""
    package = importer if path.name == "__init__.py" else importer.rpartition(".")[0]
    base = package.split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


class _Visitor(ast.NodeVisitor):
    """Collects the imports of one module, each marked module-level or function-local, and the names bound
    to casmbs modules (for ``module._name`` attribute access)."""

    def __init__(self, importer: str, path: Path, known: set[str]):
        self.importer, self.path, self.known = importer, path, known
        self.depth = 0
        self.imports: list[Import] = []
        self.module_aliases: dict[str, str] = {}
        self.attributes: list[tuple[str, str, int]] = []

    def _function(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def _add(self, module: str, name: str | None, line: int):
        if not module.startswith("casmbs"):
            module = module.split(".")[0]
        self.imports.append(Import(self.importer, module, name, self.depth > 0, line))

    def visit_Import(self, node: ast.Import):
        for alias in node.names:
            self._add(alias.name, None, node.lineno)
            if alias.name in self.known and alias.asname:
                self.module_aliases[alias.asname] = alias.name

    def visit_ImportFrom(self, node: ast.ImportFrom):
        base = _resolve(self.importer, self.path, node)
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            if sub in self.known:                       # from package import submodule
                self._add(sub, None, node.lineno)
                self.module_aliases[alias.asname or alias.name] = sub
            else:
                self._add(base, alias.name, node.lineno)

    def visit_Attribute(self, node: ast.Attribute):
        base = _dotted(node.value)
        if base and _is_private(node.attr):
            self.attributes.append((base, node.attr, node.lineno))
        self.generic_visit(node)


def _dotted(node: ast.expr) -> str | None:
    """``a.b.c`` of a chain of names and attributes, else None."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return f"{base}.{node.attr}" if base else None
    return None


def scan() -> tuple[list[Import], list[Import]]:
    """All imports of casmbs modules, and the private attribute accesses on imported casmbs modules
    (as Imports with ``name`` the attribute)."""
    known = set(modules())
    imports, attributes = [], []
    for name, path in modules().items():
        visitor = _Visitor(name, path, known)
        visitor.visit(ast.parse(path.read_text(), str(path)))
        imports += visitor.imports
        aliases = {**{m: m for m in known}, **visitor.module_aliases}     # import casmbs.x: casmbs.x._name
        attributes += [Import(name, aliases[base], attr, False, line)
                       for base, attr, line in visitor.attributes if base in aliases]
    return imports, attributes


def private_imports() -> list[Import]:
    imports, attributes = scan()
    found = [i for i in imports + attributes
             if i.module.startswith("casmbs") and i.name and _is_private(i.name) and i.module != i.importer]
    return sorted(found, key=lambda i: (i.importer, i.line))


def import_graph() -> dict[str, set[str]]:
    known = set(modules())
    graph: dict[str, set[str]] = {m: set() for m in known}
    for i in scan()[0]:
        if i.module in known and i.module != i.importer:
            graph[i.importer].add(i.module)
    return graph


def module_level_closure(roots) -> set[str]:
    """The casmbs modules that importing ``roots`` loads: module-level imports (function-local ones are lazy),
    followed transitively, each module's parent packages included."""
    known = set(modules())
    graph: dict[str, set[str]] = {m: set() for m in known}
    for i in scan()[0]:
        if i.module in known and not i.local:
            graph[i.importer].add(i.module)
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += sorted(graph[m]) + [p for p in (".".join(m.split(".")[:k]) for k in range(1, m.count(".") + 1))
                                        if p in known]
    return seen


def cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph)))
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []

    def connect(v: str):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def layer_of(module: str) -> int:
    best, level = -1, None
    for k, layer in enumerate(LAYERS):
        for prefix in layer:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, level = len(prefix), k
    if level is None:
        raise AssertionError(f"{module}: in no layer of LAYERS; add it there")
    return level


def upward_imports() -> list[Import]:
    known = set(modules())
    return [i for i in scan()[0] if i.module in known and layer_of(i.module) > layer_of(i.importer)]


def _where(i: Import) -> str:
    what = f"{i.module}.{i.name}" if i.name else i.module
    return f"{i.importer}:{i.line} imports {what}" + (" (function-local)" if i.local else "")


# ---------------------------------------------------------------- the checks


def test_no_private_names_imported_across_modules():
    found = [i for i in private_imports() if (i.importer, i.module, i.name) not in PRIVATE_ALLOWED]
    assert not found, "private names imported across modules:\n" + "\n".join(map(_where, found))


def test_no_import_cycles_even_through_function_local_imports():
    found = [c for c in cycles(import_graph()) if not _allowed_cycle(c)]
    assert not found, "import cycles: " + "; ".join(" <-> ".join(sorted(c)) for c in found)


def test_every_module_has_a_layer_and_imports_only_downward():
    for module in modules():
        layer_of(module)
    found = upward_imports()
    assert not found, "imports up the layer order:\n" + "\n".join(map(_where, found))


def test_function_local_third_party_imports_are_declared_optional_or_heavy():
    found = [i for i in scan()[0] if i.local and not i.module.startswith("casmbs")
             and i.module not in sys.stdlib_module_names and i.module not in LAZY_THIRD_PARTY]
    assert not found, "undeclared function-local imports:\n" + "\n".join(map(_where, found))


def test_planar_entry_points_do_not_load_the_spatial_modules():
    loaded = module_level_closure(PLANAR_ENTRY_POINTS)
    assert set(PLANAR_ENTRY_POINTS) <= loaded and "casmbs.fem.assembly" in loaded
    assert not loaded & SPATIAL_MODULES, f"loaded by a planar solve's imports: {sorted(loaded & SPATIAL_MODULES)}"
    assert not loaded & OPTIONAL_MODULES, f"loaded by a planar solve's imports: {sorted(loaded & OPTIONAL_MODULES)}"
    assert not loaded & FFR_MODULES, f"loaded by a planar solve's imports: {sorted(loaded & FFR_MODULES)}"


def test_allowlists_hold_only_what_still_exists():
    """An entry whose import or cycle has gone must leave the allowlist (so it only shrinks)."""
    private = {(i.importer, i.module, i.name) for i in private_imports()}
    assert PRIVATE_ALLOWED <= private, f"stale PRIVATE_ALLOWED entries: {sorted(PRIVATE_ALLOWED - private)}"
    found = cycles(import_graph())
    stale = [sorted(a) for a in CYCLES_ALLOWED if not any(c <= a for c in found)]
    assert not stale, f"stale CYCLES_ALLOWED entries: {stale}"


# ---------------------------------------------------------------- the checker itself


@pytest.fixture
def fake_package(tmp_path, monkeypatch):
    """A three-module package written to disk, scanned with the same functions."""
    root = tmp_path / "casmbs"
    (root / "fem").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "fem" / "__init__.py").write_text("")
    (root / "fem" / "a.py").write_text("from . import b\n\ndef f():\n    from .b import _hidden\n")
    (root / "fem" / "b.py").write_text("def g():\n    from . import a\n    return a._secret\n")
    (root / "fem" / "c.py").write_text("import casmbs.fem.b\n\nx = casmbs.fem.b._deep\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", root)
    return root


def test_checker_sees_private_names_and_cycles_through_local_imports(fake_package):
    found = {(i.importer, i.module, i.name, i.local) for i in private_imports()}
    assert found == {("casmbs.fem.a", "casmbs.fem.b", "_hidden", True),
                     ("casmbs.fem.b", "casmbs.fem.a", "_secret", False),
                     ("casmbs.fem.c", "casmbs.fem.b", "_deep", False)}
    assert cycles(import_graph()) == [frozenset({"casmbs.fem.a", "casmbs.fem.b"})]


def test_checker_sees_an_upward_import(fake_package):
    (fake_package / "cli.py").write_text("")
    (fake_package / "fem" / "d.py").write_text("def h():\n    from .. import cli\n")
    assert [(i.importer, i.module) for i in upward_imports()] == [("casmbs.fem.d", "casmbs.cli")]
