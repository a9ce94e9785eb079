"""The paper comparison: every method on every formulation of a problem, its tables and figures.

The formulations, design variables (names, units), outputs and bodies are the
problem's (:class:`~casmbs.design.problem.DesignProblem`); the reference rows are
the problem module's ``REFERENCE``, keyed by formulation name (:mod:`.tables`).
With the default problem (problems/robot_2dof.py) these are the paper's Tables 1-2 and Figures 3-4.

``run_report`` solves each (formulation, method) case into ``out/<formulation>_<method>/``
through :func:`casmbs.report.solve_job.run_solve_job`, or reuses a valid result already
there (``reuse``); a stale, corrupt or interrupted file is re-solved and the report says so.
Ctrl-C stops the report after writing the interrupted case's result file (status
``interrupted``); every finished case keeps its folder, so ``--reuse`` finishes the rest.
The report's numbers are read back from the result files, never from memory.

Convention checks. A problem module may declare ``CONVENTION_CHECKS``, a list of
``{"name", "text", "overrides", "formulations", "methods"}``: readings of the paper
other than the defaults, solved into ``out/check_<name>/<formulation>_<method>/``
with the problem rebuilt under ``overrides`` and tabulated against the same paper
rows, so that a default and its alternative are measured side by side.
"""
from __future__ import annotations

import html
import json
import re
import time
from pathlib import Path

import numpy as np

from ..design.problem import build_problem, load_problem_module
from ..errors import InputError
from ..fem.model3d import SpatialModel
from ..results import atomic_write_text, constraint_unit
from . import ffr_rows, tables

METHODS = ("eqsl", "simultaneous", "simultaneous-ipopt", "nested", "nested-fd")
#: solver options of a report case: the EQSL rows carry their certificate (a nested polish)
CASE_OPTIONS = {"eqsl": {"polish": "on"}, "eqsl-ffr": {"polish": "on"}}
REQUIRED = ("method", "formulation", "success", "status", "mass_kg", "iterations", "inner_iterations",
            "dynamic_simulations", "max_constraint_mm", "wall_time_s", "history", "problem")


def default_problem_path() -> Path:
    here = Path(__file__).resolve().parents[2] / "problems" / "robot_2dof.py"
    return here if here.is_file() else Path("problems/robot_2dof.py")


#: JSON types of the result fields the report reads (``None``: null allowed)
FIELD_TYPES = {"method": (str,), "formulation": (str,), "success": (bool,), "status": (str,),
               "mass_kg": (int, float), "iterations": (int,), "inner_iterations": (int, None),
               "dynamic_simulations": (int, None), "max_constraint_mm": (int, float, None),
               "wall_time_s": (int, float), "history": (list,), "problem": (dict,), "design": (dict,),
               "design_mm": (list,), "design_si": (list,)}
#: relative difference of a file's mass_kg from the mass of its design still taken as the same number
MASS_RTOL = 1e-9


def _of_types(value, kinds) -> bool:
    if value is None:
        return None in kinds
    if isinstance(value, bool) and bool not in kinds:
        return False
    return isinstance(value, tuple(k for k in kinds if k is not None))


def _design_si(data: dict, problem):
    """The design (SI) of a result file, or None where it cannot be read as one value per design variable."""
    try:
        if "design_si" in data:
            d = np.asarray(data["design_si"], dtype=float)
        elif isinstance(data.get("design"), dict):
            d = problem.from_user([float(data["design"][n]) for n in problem.design_names])
        else:
            d = np.asarray(data["design_mm"], dtype=float) * 1e-3
    except (KeyError, TypeError, ValueError):
        return None
    return d if d.shape == (len(problem.design_names),) and np.all(np.isfinite(d)) else None


def _mass_mismatch(data: dict, problem) -> str | None:
    """Why the file's mass_kg is not the mass of its design (recomputed from the model), None if it is."""
    from ..fem.assembly import assemble

    design = _design_si(data, problem)
    if design is None:
        return "corrupt (a design that is not one finite value per design variable)"
    mass = float(assemble(problem.model).structural_mass(design))
    if not abs(data["mass_kg"] - mass) <= MASS_RTOL * abs(mass):
        return f"inconsistent (mass_kg {data['mass_kg']!r} kg, but its design weighs {mass:.6g} kg)"
    return None


def valid_result(path: Path, problem, formulation: str, method: str) -> tuple:
    """(ok, reason) for a result file to be reused."""
    if not path.is_file():
        return False, "missing"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return False, f"corrupt ({exc.__class__.__name__})"
    if not isinstance(data, dict):
        return False, f"corrupt (a JSON {type(data).__name__}, not an object)"
    missing = [k for k in REQUIRED if k not in data] + ([] if "design" in data or "design_mm" in data else ["design"])
    if missing:
        return False, f"incomplete (no {', '.join(missing)})"
    wrong = [k for k, kinds in FIELD_TYPES.items() if k in data and not _of_types(data[k], kinds)]
    if wrong:
        return False, f"corrupt (wrong type of {', '.join(wrong)})"
    if data["method"] != method or data["formulation"] != formulation:
        return False, "stale (other method or formulation)"
    if data["status"] == "interrupted":
        return False, "interrupted"
    if "polish" in CASE_OPTIONS.get(method, {}) and "certificate" not in data:
        return False, "stale (no certificate)"
    if json.loads(json.dumps(data["problem"].get("params"))) != json.loads(json.dumps(problem.params)):
        return False, "stale (other problem parameters)"
    if not (path.parent / "trajectory.npz").is_file():
        return False, "incomplete (no trajectory.npz)"
    mismatch = _mass_mismatch(data, problem)
    if mismatch:
        return False, mismatch
    return True, "valid"


def run_cases(out: Path, problem, formulations, methods, reuse: bool, progress) -> dict:
    from .solve_job import run_solve_job

    results, notes = {}, []
    for form in formulations:
        results[form] = {}
        for method in methods:
            case = out / f"{form}_{method}"
            rpath = case / "result.json"
            ok, why = valid_result(rpath, problem, form, method) if reuse else (False, "not reused")
            if ok:
                progress(f"[{form} / {method}] reusing {rpath}")
            else:
                if reuse:
                    notes.append(f"{form} / {method}: result file {why}; re-solved.")
                    progress(f"[{form} / {method}] result file {why}: re-solving")
                t0 = time.perf_counter()
                progress(f"[{form} / {method}] solving ...")
                try:
                    run_solve_job(problem, form, method, problem.design0, CASE_OPTIONS.get(method, {}), case,
                                  progress=lambda m, f=form, me=method, t=t0: progress(
                                      f"[{f} / {me} {time.perf_counter() - t:6.1f} s] {m}"))
                except KeyboardInterrupt:
                    progress(f"[{form} / {method}] interrupted; the finished cases are kept in {out}, "
                             f"'casmbs report --reuse' solves the rest")
                    raise
                except Exception as exc:  # noqa: BLE001 - a failed case is reported, not fatal
                    msg = f"{exc.__class__.__name__}: {exc}"
                    progress(f"[{form} / {method}] failed: {msg}")
                    results[form][method] = {"error": tables.clip(msg.splitlines()[0])}
                    continue
            results[form][method] = json.loads(rpath.read_text())
    return {"results": results, "notes": notes}


def run_ffr_cases(out: Path, problem, problem_path: Path, small: bool, formulations, methods, reuse: bool,
                  progress) -> dict | None:
    """The FFR rows (:mod:`.ffr_rows`): each (formulation, FFR method) case solved into ``out/ffr/`` on a freshly
    built FFR problem, then its design re-simulated on ``problem`` (the nonlinear FE). None when the problem has
    no FFR counterpart; a counterpart that does not build is one failed row per case."""
    path = ffr_rows.counterpart_path(problem, problem_path)
    if path is None:
        return None
    ffr_methods = ffr_rows.selected_methods(methods)
    data = {"results": {}, "notes": [], "label": None, "file": path.name}
    for form in formulations:
        data["results"][form] = {}
        for method in ffr_methods:
            try:
                ffr_problem = ffr_rows.build_ffr_problem(path, small)
            except Exception as exc:  # noqa: BLE001 - a problem that does not build is a failed row
                data["results"][form][method] = {"error": tables.clip(f"{exc.__class__.__name__}: {exc}".splitlines()[0])}
                continue
            data["label"] = ffr_rows.formalism_label(ffr_problem)
            tag = lambda m, f=form, me=method: progress(m.replace(f"[{f} / {me}", f"[ffr {f} / {me}", 1))
            case = run_cases(out / "ffr", ffr_problem, [form], [method], reuse, tag)
            res = case["results"][form][method]
            data["notes"] += [f"FFR {n}" for n in case["notes"]]
            if not res.get("error"):
                res["cross_check"] = ffr_rows.cross_check(out / "ffr" / f"{form}_{method}", problem, form, res, tag)
            data["results"][form][method] = res
    data["label"] = data["label"] or f"FFR ({ffr_rows.FFR_MODES} modes)"
    return data


def run_checks(out: Path, mod, base_overrides: dict, reuse: bool, progress) -> list:
    """Every ``CONVENTION_CHECKS`` entry of the problem module, solved (see the module docstring)."""
    checks = []
    for chk in getattr(mod, "CONVENTION_CHECKS", ()):
        problem = build_problem(mod, **dict(base_overrides, **chk["overrides"]))
        sub = out / f"check_{chk['name']}"
        progress(f"[check {chk['name']}] {chk['text']}")
        data = run_cases(sub, problem, chk["formulations"], chk["methods"], reuse, progress)
        figs = {k: f"{sub.name}/{v}" for k, v in make_figures(sub, problem, data["results"]).items()}
        checks.append({"check": chk, "figures": figs, **data})
    return checks


def render_checks(checks: list, reference: dict, columns=None, units: dict | None = None) -> list:
    """Markdown lines of the convention checks."""
    if not checks:
        return []
    tol = reference.get("tolerance")
    parts = ["## Convention checks", "",
             "The same comparison under readings of the paper other than the defaults above "
             "(result files in the `check_*` folders).", ""]
    for c in checks:
        chk = c["check"]
        over = ", ".join(f"{k} = {v}" for k, v in chk["overrides"].items())
        parts += [f"### {chk['name']}: {over}", "", chk["text"], ""]
        for form, per_method in c["results"].items():
            rows = tables.table_rows(form, per_method, reference, columns, unit=(units or {}).get(form))
            parts += [f"Formulation {form}:", "", tables.markdown_table(rows), "",
                      tables.summary_text(form, rows, tol), ""]
            parts += figure_lines(c["figures"], form, f"{chk['name']}, {form}")
    return parts


#: figures of a formulation, in the order shown: (key suffix, caption)
FIGURES = (("mass", "mass against iteration"), ("constraint", "deviation against time at each optimum, with the limit"),
           ("deformed", "deformed shape at the maximum deviation"))


def figure_lines(figs: dict, form: str, label: str) -> list:
    """Markdown image lines of the figures of ``form`` present in ``figs`` ({key: path})."""
    out = []
    for suffix, cap in FIGURES:
        key = f"{form}_{suffix}"
        if key in figs:
            out += [f"![{label}: {cap}]({figs[key]})", ""]
    return out


def _measure_history(problem, form, case: Path):
    from ..dynamics.simulate import Trajectory
    from ..design.responses import measure_history

    z = np.load(case / "trajectory.npz")
    traj = Trajectory(t=z["t"], q=z["q"], v=z["v"], acc=z["acc"], lam=z["lam"], design=z["design"],
                      dof_names=[str(s) for s in z["dof_names"]])
    return traj, measure_history(problem, form, traj)


def make_figures(out: Path, problem, results: dict) -> dict:
    from .simulation_job import body_shapes
    from . import plots

    figs = {}
    for form, per_method in results.items():
        ok = {m: r for m, r in per_method.items()
              if not r.get("error") and (out / f"{form}_{m}" / "trajectory.npz").is_file()}   # not a failed simulation
        if not ok:
            continue
        hist = {m: ([h["iteration"] for h in r["history"]], [h["mass_kg"] for h in r["history"]]) for m, r in ok.items()}
        figs[f"{form}_mass"] = f"{form}_mass_history.png"
        plots.plot_histories(out / figs[f"{form}_mass"], hist, f"{form}: mass against iteration")
        curves, shapes = {}, []
        for m in ok:
            traj, meas = _measure_history(problem, form, out / f"{form}_{m}")
            curves[m] = (traj.t, meas)
            k = int(np.argmax(meas))
            if not isinstance(problem.model, SpatialModel):
                f, rg = body_shapes(problem, traj, k)
                shapes.append((f"{m}, t = {traj.t[k]:.3f} s", f, rg))
        figs[f"{form}_constraint"] = f"{form}_constraint.png"
        formulation = problem.formulation(form)
        plots.plot_constraint_curves(out / figs[f"{form}_constraint"], curves, formulation.limit,
                                     f"{form}: constraint at each optimum", unit=constraint_unit(formulation))
        if isinstance(problem.model, SpatialModel):     # a planar drawing; report.html animates the 3-D shapes
            continue
        figs[f"{form}_deformed"] = f"{form}_deformed.png"
        plots.plot_deformed(out / figs[f"{form}_deformed"], shapes, 100.0,
                            f"{form}: {problem.name} at its maximum deviation, deformation x100 (grey: rigid)")
    return figs


def conventions_text(problem, defaults: dict | None = None, report_dir=None) -> str:
    """The settings of the run: step, rho_inf, start, each formulation's instants, every parameter
    (``*``: changed from the problem file's ``PARAMS`` default ``defaults``); the conventions page is
    linked relative to ``report_dir``."""
    forms = "; ".join(f"{f.name}: {len(f.instants)} instants from {f.instants[0]:g} to {f.instants[-1]:g} s, "
                      f"simulated to {f.t_end:g} s" for f in problem.formulations.values() if f.instants)
    design = ", ".join(f"{n} [{u}]" for n, u in zip(problem.design_names, problem.units))
    defaults = defaults or {}
    params = ", ".join(f"{k} = {v}" + ("*" if k in defaults and defaults[k] != v else "")
                       for k, v in problem.params.items())
    text = (f"Settings: h = {problem.h} s, rho_inf = {problem.rho_inf}, start '{problem.start}'; design variables "
            f"{design}; constraint instants: {forms}.")
    if params:
        text += f" Problem parameters ({'* = changed from the default' if defaults else 'PARAMS'}): {params}."
    return text + f" Conventions, each reading and its evidence: {tables.conventions_link(report_dir)}."


def render_markdown(problem, data: dict, figs: dict, reference: dict, defaults: dict | None = None,
                    report_dir=None) -> str:
    reference = reference or {}
    tol = reference.get("tolerance")
    columns = tables.design_columns(problem)
    parts = [f"# casmbs: {problem.name}" + (": the paper comparison" if reference.get("source", "").startswith("paper") else ""), "",
             f"Problem `{problem.name}`. Generated by `casmbs report`; every number below is read from the "
             f"result files beside this report.", "", conventions_text(problem, defaults, report_dir), ""]
    ffr = data.get("ffr") or {"results": {}, "notes": []}
    notes = data["notes"] + ffr["notes"]
    if notes:
        parts += ["Re-solved cases:", ""] + [f"- {n}" for n in notes] + [""]
    for num, form in enumerate(problem.formulations, start=1):
        if form not in data["results"] and form not in ffr["results"]:
            continue
        unit = constraint_unit(problem.formulation(form))
        rows = tables.table_rows(form, data["results"].get(form, {}), reference, columns, unit=unit)
        if form in ffr["results"]:
            rows += tables.table_rows(form, ffr["results"][form], reference, columns, unit=unit,
                                      formalism=ffr["label"], reference_rows=False)
        note = (["Percentages: difference from the paper's row of the same method "
                 "(EQSL row for EQSL, integrated row for the integrated methods).", ""]
                if reference.get(form) else [])
        parts += [f"## Table {num}: formulation {form}", "", problem.formulation(form).description, "",
                  tables.markdown_table(rows, columns), "", *note, *ffr_note(ffr, form),
                  tables.summary_text(form, rows, tol), ""]
        parts += figure_lines(figs, form, form)
    parts += render_checks(data.get("checks", []), reference, columns,
                           {f.name: constraint_unit(f) for f in problem.formulations.values()})
    return "\n".join(parts) + "\n"


def ffr_note(ffr: dict, form: str) -> list:
    """The lines that say what the FFR rows of ``form`` are, if the table has any."""
    if form not in ffr["results"]:
        return []
    return [f"FFR rows ({ffr['label']}): the same robot with floating-frame links "
            f"(`{ffr['file']}`; result files in "
            f"`ffr/`), solved by the integrated (nested) method and the Kang-Park-Arora ESL (`eqsl-ffr`); "
            f"'on nonlinear FE' is each row's design re-simulated on the nonlinear-FE model of this report "
            f"(the cross-formalism check).", ""]


def markdown_to_html(md: str) -> str:
    """A small converter for the report's own markdown (headings, tables, lists, images)."""
    out, in_table, in_list = [], False, False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
            if set(line.replace("|", "").strip()) <= {"-"}:
                continue
            if not in_table:
                out.append("<table>")
                out.append("<tr>" + "".join(f"<th>{c}</th>" for c in cells) + "</tr>")
                in_table = True
            else:
                out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            out.append("</table>")
            in_table = False
        if line.startswith("- "):
            if not in_list:
                out.append("<ul>")
                in_list = True
            out.append(f"<li>{html.escape(line[2:])}</li>")
            continue
        if in_list:
            out.append("</ul>")
            in_list = False
        m = re.match(r"!\[(.*)\]\((.*)\)", line)
        if m:
            out.append(f'<p><img src="{html.escape(m.group(2))}" alt="{html.escape(m.group(1))}" width="640"></p>')
        elif line.startswith("## "):
            out.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            out.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.strip():
            out.append("<p>" + re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', html.escape(line)) + "</p>")
    if in_table:
        out.append("</table>")
    if in_list:
        out.append("</ul>")
    style = "body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse;font-size:12px}" \
            "td,th{border:1px solid #999;padding:2px 5px}"
    return f"<!doctype html><html><head><meta charset='utf-8'><title>casmbs report</title><style>{style}</style>" \
           f"</head><body>\n" + "\n".join(out) + "\n</body></html>\n"


def check_formalism(formalism: str) -> str:
    """``formalism`` if it is one of :data:`casmbs.report.ffr_rows.FORMALISMS`, else an InputError naming it."""
    if formalism not in ffr_rows.FORMALISMS:
        raise InputError(f"formalism: must be one of {', '.join(ffr_rows.FORMALISMS)}, got {formalism!r}")
    return formalism


def run_report(out: Path, reuse: bool = False, small: bool = False, problem_path=None, methods=None,
               formulations=None, progress=print, checks: bool = True, formalism: str = "both") -> dict:
    """Solve (or reuse) every (formulation, method) case of the problem and write report.md/html.

    ``formulations``: a subset of the problem's (default: all, in its order). ``formalism``: "nonlinear"
    (the problem's own rows and convention checks), "ffr" (the rows of its FFR counterpart only,
    :mod:`.ffr_rows`) or "both" (default)."""
    check_formalism(formalism)
    path = Path(problem_path) if problem_path else default_problem_path()
    mod = load_problem_module(str(path))
    base = dict(getattr(mod, "SMALL", {})) if small else {}
    problem = build_problem(mod, **base)
    for form in formulations or ():
        problem.formulation(form)
    if formalism == "ffr" and ffr_rows.counterpart_path(problem, path) is None:
        raise InputError(f"formalism 'ffr': problem {problem.name!r} has no floating-frame counterpart (its file "
                         f"{path} names none in FFR_COUNTERPART, or that file is missing)")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    forms = list(formulations or problem.formulations)
    nonlinear = formalism in ("nonlinear", "both")
    data = run_cases(out, problem, forms, methods or METHODS, reuse, progress) if nonlinear else \
        {"results": {}, "notes": []}
    t_ffr = time.perf_counter()
    data["ffr"] = (run_ffr_cases(out, problem, path, small, forms, methods, reuse, progress)
                   if formalism in ("ffr", "both") else None)
    if data["ffr"] is not None:
        progress(f"FFR rows done in {time.perf_counter() - t_ffr:.1f} s")
    figs = make_figures(out, problem, data["results"])
    data["checks"] = run_checks(out, mod, base, reuse, progress) if checks and nonlinear else []
    md = render_markdown(problem, data, figs, getattr(mod, "REFERENCE", {}), getattr(mod, "PARAMS", None), out)
    atomic_write_text(out / "report.md", md)
    atomic_write_text(out / "report.html", markdown_to_html(md))
    # interactive report.html: animations and curves (casmbs.report.viewer_pages; kept static without Plotly)
    from .viewer_pages import missing_message, write_report_page
    if write_report_page(out, problem, data, markdown_to_html(md)) is None:
        progress(missing_message("interactive report.html (animations)"))
    progress(f"report done in {time.perf_counter() - t0:.1f} s")
    data["not_run"], data["cases"] = cases_not_run(data)
    return data


def cases_not_run(data: dict) -> tuple:
    """(labels of the cases that raised instead of giving a result, number of cases), over the main
    cases and the convention checks. A method's own failure (infeasible, not converged) is a result
    and is not counted."""
    groups = [("", data["results"])] + [(f"check {c['check']['name']}: ", c["results"]) for c in data.get("checks", ())]
    if data.get("ffr"):
        groups.append(("FFR ", data["ffr"]["results"]))
    labels, total = [], 0
    for prefix, results in groups:
        for form, per_method in results.items():
            for method, r in per_method.items():
                total += 1
                if r.get("error"):
                    labels.append(f"{prefix}{form} / {method} ({r['error']})")
    return labels, total
