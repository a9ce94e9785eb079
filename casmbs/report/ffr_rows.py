"""The floating-frame (FFR) rows of the paper comparison: the same tables solved on FFR links.

The report's problem file may name an FFR counterpart, a problem file beside it, in its module
attribute ``FFR_COUNTERPART`` (``problems/robot_2dof.py`` names ``robot_ffr.py``, the same robot with
Craig-Bampton links). Its rows are the integrated (nested) method and the Kang-Park-Arora ESL
(``eqsl-ffr``), each solved by the ordinary solve job into ``out/ffr/<formulation>_<method>/``
on a freshly built FFR problem (``eqsl-ffr`` with ``basis=cycle`` leaves the model at its
returned design's basis, so no case may inherit another's).

The cross-formalism check: every FFR optimum's design is re-simulated on the report's own
(nonlinear-FE) problem with the careful stepper, and that maximum is written to
``nonlinear_resimulation.json`` beside the case's ``result.json`` and read back from there:
the design found on the FFR model, measured on the nonlinear beams.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..design.problem import build_problem, load_problem_module
from ..errors import CasmbsError
from ..results import atomic_write_json
from .tables import FFR_PARTNER

#: ``--formalism``: the rows a report solves
FORMALISMS = ("nonlinear", "ffr", "both")
#: problem name -> the problem file (beside it) of the same system with FFR bodies
#: FFR method -> the nonlinear-FE method it stands beside (``--methods`` selects the pair)
FFR_METHODS = FFR_PARTNER
#: fixed-interface modes per link of the report's FFR rows. docs/ffr.md (scripts/bench_ffr.py, full
#: horizons, basis at the design): 1, 2, 4 and 10 modes per link are all within 0.30 % (Eq. 22) and 0.16 %
#: (Eq. 23) of the nonlinear-FE robot, the rest being the FFR's linear kinematics, not truncation. 2 rather
#: than 1: the second bending mode per link is a margin where the optimum's design moves the frequencies
#: (the Eq. 22 eqsl-ffr optimum: 1.2022 kg with 1 mode, 1.2103 kg with 2, the nonlinear FE's EQSL 1.2087 kg),
#: for 2 elastic coordinates more; and it is the problem's SMALL count, so --small tabulates the same basis
FFR_MODES = 2
#: the result file of the cross-formalism check, beside the case's result.json
CROSS_CHECK_FILE = "nonlinear_resimulation.json"


def counterpart_path(problem, problem_path: Path) -> Path | None:
    """The FFR problem file that ``problem``'s file names in ``FFR_COUNTERPART`` (beside it), None when it
    names none or that file is missing."""
    name = getattr(load_problem_module(str(problem_path)), "FFR_COUNTERPART", None)
    if name is None:
        return None
    path = Path(problem_path).resolve().parent / name
    return path if path.is_file() else None


def build_ffr_problem(path: Path, small: bool, modes: int = FFR_MODES):
    """The FFR problem at the report's size: its SMALL overrides when ``small``, then ``modes``."""
    mod = load_problem_module(str(path))
    base = dict(getattr(mod, "SMALL", {})) if small else {}
    base["modes"] = modes
    return build_problem(mod, **base)


def formalism_label(ffr_problem) -> str:
    """``FFR (Craig-Bampton, k modes)`` (or the problem's other reduction) of the FFR rows."""
    p = ffr_problem.params
    reduction = {"craig-bampton": "Craig-Bampton", "modal": "modal"}.get(p.get("reduction"), str(p.get("reduction")))
    return f"FFR ({reduction}, {p.get('modes')} modes)"


def cross_check(case: Path, nl_problem, formulation: str, result: dict, progress) -> dict:
    """The FFR result's design re-simulated on ``nl_problem`` (careful stepper): the file
    :data:`CROSS_CHECK_FILE` in ``case``, reused while its design and the nonlinear problem's parameters are
    the same. ``{"max_constraint", "constraint_unit", "t_max_s", ...}`` or ``{"error": ...}``."""
    from .solve_job import resimulate
    from ..results import constraint_unit

    path = case / CROSS_CHECK_FILE
    design = result.get("design_si")
    if not isinstance(design, list) or len(design) != len(nl_problem.design_names):
        return {"error": f"no design of {len(nl_problem.design_names)} values to re-simulate"}
    key = {"design_si": design, "params": json.loads(json.dumps(nl_problem.params)), "formulation": formulation}
    old = _read(path)
    if old is not None and all(old.get(k) == v for k, v in key.items()):
        return old
    progress(f"[ffr {formulation} / {result.get('method')}] re-simulating its design on {nl_problem.name} ...")
    try:
        check = resimulate(nl_problem, formulation, np.asarray(design, dtype=float))
    except (CasmbsError, RuntimeError) as exc:      # a failed simulation is a cell, not a crash
        data = dict(key, error=f"{exc.__class__.__name__}: {exc}".splitlines()[0])
    else:
        unit = constraint_unit(nl_problem.formulation(formulation))
        value = check["max_mm"] if unit == "mm" else 1e-3 * check["max_mm"]
        data = dict(key, problem=nl_problem.name, max_constraint=value, constraint_unit=unit, t_max_s=check["t_max"])
    atomic_write_json(path, data)
    return data


def _read(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def selected_methods(methods) -> list:
    """The FFR methods whose nonlinear-FE partner is among ``methods`` (all of them when None)."""
    return [m for m, partner in FFR_METHODS.items() if methods is None or partner in methods or m in methods]
