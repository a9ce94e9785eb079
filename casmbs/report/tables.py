"""The paper's tables (one per formulation) beside ours, with per-cell percentage differences.

Pure functions of result dicts (as read from ``result.json``) and the problem's
REFERENCE; no solving, no plotting. One design column per design variable of the
problem, in its unit (``<name> [<unit>]``). REFERENCE is keyed
by formulation name, then by row label; a row gives ``mass_kg``, ``iterations``,
``inner_iterations`` (each optional) and its design as ``design`` (by name or in
order, in the variables' units) or ``design_mm``; the rows labelled "EQSL" and
"integrated" are the ones our methods are compared with (:data:`PAPER_ROW_FOR`).
"""
from __future__ import annotations

import os
from pathlib import Path

from ..results import constraint_maximum

METHOD_LABELS = {"eqsl": "EQSL", "simultaneous": "integrated, simultaneous",
                 "simultaneous-ipopt": "integrated, simultaneous, Ipopt", "nested": "integrated, nested (exact AD)",
                 "nested-fd": "integrated, nested-fd (paper's FD)", "eqsl-ffr": "EQSL, Kang-Park-Arora (eqsl-ffr)"}
PAPER_ROW_FOR = {"eqsl": "EQSL", "simultaneous": "integrated", "simultaneous-ipopt": "integrated", "nested": "integrated",
                 "nested-fd": "integrated", "eqsl+nested": "integrated", "eqsl-ffr": "EQSL"}
#: the formalism cell of the rows given none (the paper's and the problem's own)
DEFAULT_FORMALISM = "nonlinear FE"
#: FFR method -> the nonlinear-FE method its row is compared with (and run beside: ``--methods``)
FFR_PARTNER = {"nested": "nested", "eqsl-ffr": "eqsl"}
#: the solver a simultaneous row names after its label (``solver=auto`` picks one per problem)
SOLVER_LABELS = {"condensed": "condensed SQP", "ipopt": "Ipopt", "fatrop": "fatrop"}
#: the repository's page on the modelling conventions, linked from the report
CONVENTIONS_DOC = Path(__file__).resolve().parents[2] / "docs" / "conventions.md"


#: the table head of each constraint unit
UNIT_HEADS = {"mm": "mm", "1": "ratio"}


def conventions_link(report_dir=None) -> str:
    """Markdown link to docs/conventions.md: relative to ``report_dir`` (the folder of the report that
    holds the link) when this checkout has the page, else the bare repository path."""
    target = "docs/conventions.md"
    if report_dir is not None and CONVENTIONS_DOC.is_file():
        try:
            target = Path(os.path.relpath(CONVENTIONS_DOC, Path(report_dir).resolve())).as_posix()
        except ValueError:          # another drive (Windows): no relative path exists
            pass
    return f"[docs/conventions.md]({target})"


def clip(text: str, width: int = 200) -> str:
    """``text`` in at most ``width`` characters: whole, or cut after its last whole word with " ..."."""
    if len(text) <= width:
        return text
    head = text[:width - 4]
    if " " in head and not text[width - 4].isspace():
        head = head.rsplit(" ", 1)[0]
    return head.rstrip(" ,;:") + " ..."


def pct(ours, ref):
    if ours is None or ref in (None, 0):
        return None
    return 100.0 * (ours - ref) / ref


def _fmt(x, nd=3):
    return "-" if x is None else f"{x:.{nd}f}"


def _fmt_pct(p, nd=1):
    return "" if p is None else f" ({p:+.{nd}f} %)"


def design_columns(problem) -> list:
    """[(name, unit, factor to SI)] of the problem's design variables, in declared order."""
    return [(n, u, float(f)) for n, u, f in zip(problem.design_names, problem.units, problem.unit_factors)]


def _default_columns(n: int) -> list:
    return [(f"d{k + 1}", "mm", 1e-3) for k in range(n)]


def result_design(res: dict, columns: list) -> list:
    """Design values of a result dict in the columns' units: ``design`` {name: value} or ``design_mm``."""
    if isinstance(res.get("design"), dict):
        return [res["design"].get(n) for n, _, _ in columns]
    return _mm_values(res.get("design_mm"), columns)


def reference_design(ref: dict, columns: list) -> list:
    """Design values of a REFERENCE row: ``design`` by name (dict) or in order (list), in the
    variables' units, or ``design_mm`` (mm, in order)."""
    d = ref.get("design")
    if isinstance(d, dict):
        return [d.get(n) for n, _, _ in columns]
    if isinstance(d, (list, tuple)):
        return list(d) + [None] * (len(columns) - len(d))
    return _mm_values(ref.get("design_mm"), columns)


def _mm_values(vals, columns: list) -> list:
    if vals is None:
        return [None] * len(columns)
    out = []
    for v, (_, unit, factor) in zip(vals, columns):
        out.append(v if unit == "mm" or v is None else v * 1e-3 / factor)
    return out + [None] * (len(columns) - len(out))


def table_rows(formulation: str, results: dict, reference: dict, columns: list | None = None,
               unit: str | None = None, formalism: str = DEFAULT_FORMALISM, reference_rows: bool = True) -> list:
    """Rows (dicts) of the comparison table: reference rows first (``reference_rows``), then ours.

    ``columns``: the design variables [(name, unit, factor to SI)] (:func:`design_columns`);
    by default d1..dn in mm, n from the results. Each row's ``design`` is in the columns' units.
    ``unit``: the formulation's constraint unit (:func:`casmbs.results.constraint_unit`), needed to
    read a ratio from a result file written before ``constraint_unit``; each row's
    ``max_constraint`` is in ``constraint_unit`` ("mm", or "1" for a ratio).
    ``formalism``: the formalism cell of our rows (the reference rows': :data:`DEFAULT_FORMALISM`); an FFR
    row (any other formalism) names its basis after its method (:func:`basis_label`)
    and carries its design's re-simulation on the nonlinear FE (``cross_check``, the result's field).
    """

    refs = reference.get(formulation, {}) if reference else {}
    if columns is None:
        n = max([len(r.get("design_mm") or r.get("design") or []) for r in [*results.values(), *refs.values()]] or [0])
        columns = _default_columns(n)
    rows = []
    for label, ref in (refs.items() if reference_rows else ()):
        if ref.get("mass_kg") is None:      # a check value of another kind (e.g. a maximum at a design), not a row
            continue
        rows.append({"source": ref.get("source", "paper" if label in PAPER_ROW_FOR.values() else "literature"),
                     "method": label, "mass_kg": ref.get("mass_kg"), "iterations": ref.get("iterations"),
                     "inner_iterations": ref.get("inner_iterations"), "design": reference_design(ref, columns),
                     "formalism": DEFAULT_FORMALISM})
    for method, res in results.items():
        ref = refs.get(PAPER_ROW_FOR.get(method, ""), None)
        label = METHOD_LABELS.get(method, method)
        if method == "simultaneous" and res.get("solver") in SOLVER_LABELS:
            label += f" ({SOLVER_LABELS[res['solver']]})"
        ffr = formalism != DEFAULT_FORMALISM
        if ffr and not res.get("error"):
            label += f", {basis_label(res)}"
        row = {"source": "casmbs", "method": label, "key": method, "result": res, "formalism": formalism}
        if res.get("error"):
            row["error"] = res["error"]
            rows.append(row)
            continue
        row.update({
            "mass_kg": res["mass_kg"], "iterations": res["iterations"], "inner_iterations": res["inner_iterations"],
            "design": result_design(res, columns), "success": res["success"], "status": res["status"],
            "dynamic_simulations": res["dynamic_simulations"], "static_solves": res.get("static_solves"),
            "wall_time_s": res["wall_time_s"], "kkt": res.get("kkt"), "certificate": res.get("certificate"),
        })
        row["max_constraint"], row["constraint_unit"] = constraint_maximum(res, unit)
        row["max_constraint_mm"] = row["max_constraint"] if row["constraint_unit"] == "mm" else None
        row["nonlinear_max"] = (res.get("cross_check") or {}).get("max_constraint") if ffr else row["max_constraint"]
        if ffr and res.get("cross_check"):
            row["cross_check"] = res["cross_check"]
        if ref is not None:
            row["pct"] = {"mass_kg": pct(res["mass_kg"], ref.get("mass_kg")),
                          "iterations": pct(res["iterations"], ref.get("iterations")),
                          "inner_iterations": pct(res["inner_iterations"], ref.get("inner_iterations")),
                          "design": [pct(a, b) for a, b in zip(row["design"], reference_design(ref, columns))]}
        rows.append(row)
    for row in rows:
        row["columns"] = columns
    return rows


def basis_label(result: dict) -> str:
    """The basis mode of an FFR result, as its row says it.

    ``eqsl-ffr``: its option ``basis`` (``eqsl_options.basis``: cycle or fixed). ``nested``: the result key
    ``ffr_basis`` (a mode name such as ``follow`` or ``fixed``, or a dict with a ``mode``) where the method
    reports it; a result without that key ran the problem's fixed basis."""
    mode = result.get("ffr_basis")
    if isinstance(mode, dict):          # the nested method's record: {"ffr_basis": mode, "bases_computed": ...}
        mode = mode.get("mode", mode.get("ffr_basis"))
    if mode is None and result.get("method") == "eqsl-ffr":
        mode = (result.get("eqsl_options") or {}).get("basis")
    return {None: "fixed basis", "fixed": "fixed basis", "follow": "basis following the design",
            "cycle": "basis recomputed each cycle"}.get(mode, f"basis {mode}")


def _int(x) -> str:
    return "-" if x is None else str(x)


def markdown_table(rows: list, columns: list | None = None) -> str:
    """The comparison table; one design column per variable, ``name [unit]``; with FFR rows (any with a
    ``cross_check``) a column of each design's maximum re-simulated on the nonlinear FE."""
    if columns is None:
        columns = rows[0]["columns"] if rows else []
    design_head = "".join(f"| {n} [{u}] " for n, u, _ in columns)
    unit = next((r["constraint_unit"] for r in rows if "constraint_unit" in r), "mm")
    crossed = any("cross_check" in r for r in rows)
    head = ("| source | method | formalism | mass [kg] | iterations | inner it. " + design_head +
            f"| dyn. sims | static solves | wall [s] | re-sim. max [{UNIT_HEADS[unit]}] "
            + (f"| on nonlinear FE [{UNIT_HEADS[unit]}] " if crossed else "") + "| KKT residual | certified gap |")
    n_cells = head.count("|") - 1
    lines = [head, "|" + "---|" * n_cells]
    for r in rows:
        formalism = r.get("formalism", DEFAULT_FORMALISM)
        if r.get("error"):
            lines.append(f"| {r['source']} | {r['method']} | {formalism} | failed: {r['error']} |" + " |" * (n_cells - 4))
            continue
        p = r.get("pct", {})
        dp = p.get("design", [None] * len(columns))
        kkt = r.get("kkt") or {}
        cells = [
            r["source"], r["method"] + ("" if r.get("success", True) else " (FAILED: " + str(r.get("status")) + ")"),
            formalism, _fmt(r["mass_kg"], 4) + _fmt_pct(p.get("mass_kg"), 2),
            _int(r["iterations"]) + _fmt_pct(p.get("iterations")),
            _int(r["inner_iterations"]) + _fmt_pct(p.get("inner_iterations")),
            *[_fmt(d, 2) + _fmt_pct(q) for d, q in zip(r["design"], dp)],
            str(r.get("dynamic_simulations", "-")), "-" if r.get("static_solves") is None else str(r["static_solves"]),
            _fmt(r.get("wall_time_s"), 1) if "wall_time_s" in r else "-",
            _fmt(r.get("max_constraint"), 4) if "max_constraint" in r else "-",
            *([nonlinear_cell(r)] if crossed else []),
            (f"{kkt['stationarity']:.1e}" if kkt.get("stationarity") is not None else "-") if "kkt" in r else "-",
            certified_gap(r.get("certificate")),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def nonlinear_cell(row: dict) -> str:
    """The ``on nonlinear FE`` cell: the design's maximum on the nonlinear FE (an FFR row's cross-check, a
    nonlinear row's own re-simulation), or why the cross-check did not run."""
    cross = row.get("cross_check") or {}
    if cross.get("error"):
        return "failed: " + clip(cross["error"], 80)
    return _fmt(row.get("nonlinear_max"), 4)


def certified_gap(cert: dict | None) -> str:
    """The certificate's cell: the EQSL's mass gap to the nested KKT point reached from its design."""
    if not cert:
        return "-"
    if not cert.get("success"):
        return f"polish {cert.get('status')}"
    return f"{100 * cert['mass_gap_rel']:+.2f} % (to {cert['polished_mass_kg']:.4f} kg)"


def certificate_sentence(cert: dict) -> str:
    """The certificate of an EQSL row, in words (:mod:`casmbs.methods.eqsl.certificate`)."""
    design = ", ".join(f"{v:.2f}" for v in cert["polished_design_mm"])
    return (f"certified gap {100 * cert['mass_gap_rel']:+.2f} %: the nested polish from the EQSL design "
            f"({cert['status']}) reaches {cert['polished_mass_kg']:.4f} kg at ({design}) mm, KKT residual "
            f"{cert['kkt_residual']:.1e}, in {cert['iterations']} iterations, {cert['simulations']} simulations, "
            f"{cert['wall_time_s']:.1f} s")


def summary_text(formulation: str, rows: list, tol: dict | None) -> str:
    """Generated sentences: what agrees with the paper and what does not (``tol``: REFERENCE["tolerance"])."""
    out, tol = [], tol or {}
    paper = {r["method"]: r for r in rows if r["source"] == "paper"}
    for r in rows:
        if r["source"] != "casmbs":
            continue
        if r.get("error"):
            out.append(f"- {r['method']}: did not run ({r['error']}).")
            continue
        p = r.get("pct")
        ref = paper.get(PAPER_ROW_FOR.get(r["key"], ""), None)
        parts = [f"- {r['method']}: {'converged' if r['success'] else 'FAILED (' + str(r['status']) + ')'}"
                 f", mass {r['mass_kg']:.3f} kg"]
        if p and ref and p["mass_kg"] is not None:
            within = (lambda x, key: "" if key not in tol else
                      f" ({'within' if x <= 100 * tol[key] else 'OUTSIDE'} {100 * tol[key]:.0f} %)")
            parts.append(f"{p['mass_kg']:+.2f} % from the paper's {ref['mass_kg']:.3f} kg"
                         + within(abs(p["mass_kg"]), "mass_rel"))
            diffs = [abs(x) for x in p["design"] if x is not None]
            if diffs:
                parts.append(f"largest design difference {max(diffs):.1f} %" + within(max(diffs), "design_rel"))
        if r.get("max_constraint") is not None and r.get("constraint_unit") == "1":
            parts.append(f"re-simulated max constraint {r['max_constraint']:.4f} (ratio)")
        elif r.get("max_constraint_mm") is not None and "max_constraint_mm" in tol:
            lo, hi = tol["max_constraint_mm"]
            inside = lo <= r["max_constraint_mm"] <= hi
            parts.append(f"re-simulated max constraint {r['max_constraint_mm']:.4f} mm "
                         f"({'inside' if inside else 'outside'} [{lo}, {hi}] mm)")
        parts.append(f"{r['dynamic_simulations']} dynamic simulations, {r['wall_time_s']:.1f} s")
        kkt = r.get("kkt") or {}
        if kkt.get("stationarity") is not None:
            act = ", ".join(f"{t:.2f}" for t in kkt.get("active_instants_s", []))
            active = (f"active aggregates {', '.join(map(str, kkt['active_aggregates'])) or 'none'}"
                      if kkt.get("active_aggregates") is not None else
                      f"active instants t = {act} s" if act else "no active instant")
            infeasible = r.get("status") == "infeasible_on_dynamic_problem"
            verdict = ("NOT a KKT point: infeasible on the dynamic problem" if infeasible else
                       "a KKT point" if kkt["stationarity"] < 1e-4 else "NOT a KKT point")
            parts.append(f"KKT stationarity residual on the dynamic problem {kkt['stationarity']:.1e} "
                         f"({active}; {verdict} "
                         f"at a 1e-4 threshold)")
            sets = kkt.get("active_set") or {}
            if sets.get("sets_differ"):
                given = "; ".join(f"{k} t = {', '.join(f'{t:.3g}' for t in sets[k + '_instants_s'])} s"
                                  for k in ("multipliers", "driver", "values")
                                  if sets.get(k + "_instants_s") is not None)
                parts.append(f"the candidate active sets differ ({given}); the check used the set from the "
                             f"{sets['source']}")
            if (kkt.get("at_limit") or {}).get("multiplier_off_max"):
                parts.append("note: the KKT multipliers sit on instants below the largest active value, none on it")
        if r.get("certificate") and r["certificate"].get("polished_mass_kg") is not None:
            parts.append(certificate_sentence(r["certificate"]))
        if r["result"].get("eqsl_frame"):
            parts.append(f"ESL frame {r['result']['eqsl_frame']} ({r['result'].get('eqsl_frame_reason', '')})")
        if r["result"].get("mapping_exact") is False:
            parts.append("note: " + str(r["result"].get("mapping_note", "the EQSL constraint mapping is not exact")))
        if r.get("cross_check"):
            parts.append(cross_check_sentence(r))
        out.append(", ".join(parts) + ".")
    ours = [r for r in rows if r["source"] == "casmbs" and r.get("formalism", DEFAULT_FORMALISM) == DEFAULT_FORMALISM]
    best = [r for r in ours if not r.get("error") and r.get("success") and r["key"] != "eqsl"]
    eqsl = [r for r in ours if r.get("key") == "eqsl" and not r.get("error")]
    if best and eqsl:
        b = min(best, key=lambda r: r["mass_kg"])
        gap = 100 * (eqsl[0]["mass_kg"] - b["mass_kg"]) / b["mass_kg"]
        out.append(f"- EQSL against the lightest integrated result ({b['method']}): mass gap {gap:+.2f} %. "
                   "An EQSL fixed point need not be an optimum of the dynamic problem (Stolpe 2014); the KKT "
                   "column says whether it is one here.")
    out += formalism_sentences(rows)
    return "\n".join(out)


def cross_check_sentence(row: dict) -> str:
    """An FFR row's design measured on the nonlinear FE, in words."""
    cross = row["cross_check"]
    if cross.get("error"):
        return f"its design re-simulated on the nonlinear FE: failed ({cross['error']})"
    u = " mm" if cross.get("constraint_unit", "mm") == "mm" else " (ratio)"
    diff = pct(cross["max_constraint"], row.get("max_constraint"))
    return (f"its design re-simulated on the nonlinear FE ({cross.get('problem')}): max {cross['max_constraint']:.4f}{u} "
            f"at t = {cross['t_max_s']:.3g} s" + ("" if diff is None else f", {diff:+.2f} % from the FFR's own"))


def formalism_sentences(rows: list) -> list:
    """Each FFR row against the nonlinear-FE row of its partner method: mass and largest design difference."""
    nonlinear = {r["key"]: r for r in rows if r["source"] == "casmbs" and not r.get("error")
                 and r.get("formalism", DEFAULT_FORMALISM) == DEFAULT_FORMALISM}
    out = []
    for r in rows:
        if r["source"] != "casmbs" or r.get("error") or r.get("formalism", DEFAULT_FORMALISM) == DEFAULT_FORMALISM:
            continue
        partner = nonlinear.get(FFR_PARTNER.get(r["key"], ""))
        if partner is None:
            continue
        diffs = [abs(x) for x in (pct(a, b) for a, b in zip(r["design"], partner["design"])) if x is not None]
        out.append(f"- {r['formalism']}, {r['method']} against the nonlinear FE's {partner['method']}: mass "
                   f"{pct(r['mass_kg'], partner['mass_kg']):+.2f} %" +
                   (f", largest design difference {max(diffs):.1f} %" if diffs else "") + ".")
    return out
