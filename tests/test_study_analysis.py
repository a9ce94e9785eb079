"""The study's analysis on hand-built tables: clustering of optima, sweeps, mass gaps, the Pareto front, study.md.

No solve and no cluster: the rows are dicts with the study table's columns (casmbs.study.table), built
here by hand; every expected number is computed by hand in the test from the module rules:

* same optimum: max_v |d_i,v - d_j,v| / (upper_v - lower_v) <= 0.01 and |m_i - m_j| <= 1e-3 min(m_i, m_j),
  connected groups (single linkage), ranked by mass (casmbs.study.cluster);
* a sweep point's value: the lightest successful row; the gap: EQSL minus integrated (casmbs.study.table).

Bounds are 20..60 mm for both variables, so the design tolerance is 0.4 mm.
"""
from __future__ import annotations

import pytest

from casmbs.study.cases import Case
from casmbs.study.cluster import cluster_optima, design_of, group_key
from casmbs.study.table import best_per_point, mass_gaps, multistart_groups, write_summary

NAMES = ("d1", "d2")
LO, UP = 20.0, 60.0


def _row(key, *, start=-1, mass=1.0, design=(40.0, 30.0), success=True, status="converged", formulation="eq22",
         method="nested", kkt=1e-8, max_mm=1.0, start_design=(50.0, 50.0), **sweep):
    row = {"key": key, "case": int(key[1:]) if key[1:].isdigit() else 0, "formulation": formulation,
           "method": method, "start": start, "success": success, "status": status, "mass_kg": mass,
           "kkt_stationarity": kkt, "max_constraint_mm": max_mm, "error": "", "kkt_error": "", **sweep}
    for n, d, s in zip(NAMES, design, start_design):
        row.update({f"{n}_mm": d, f"start_{n}_mm": s, f"lower_{n}_mm": LO, f"upper_{n}_mm": UP})
    return row


def _case(method="nested", formulation="eq22", start=0, sweep=()):
    return Case(index=0, problem="/abs/robot_2dof.py", small=True, sets=(("h", "2e-3"),), sweep=sweep,
                formulation=formulation, method=method, options=(), start=start, design0=(0.05, 0.05),
                design_names=NAMES, lower=(0.02, 0.02), upper=(0.06, 0.06))


# -- the multi-start: two optima, a near duplicate, a failed case ----------------------------------------

def _multistart():
    return [
        _row("k0", start=0, mass=1.2009, design=(45.31, 32.26), kkt=1.2e-7, start_design=(25.0, 55.0)),
        # near duplicate of k0: 0.19 mm = 0.00475 of the range, mass 4e-5 relative
        _row("k1", start=1, mass=1.20095, design=(45.50, 32.10), kkt=3.0e-6, max_mm=0.9999),
        # the other optimum: d1 0.91 mm = 0.0228 of the range from k0, 1.25 % lighter
        _row("k2", start=2, mass=1.1859, design=(44.40, 31.71), kkt=8.0e-9),
        _row("k3", start=3, mass=1.35, design=(50.0, 40.0), success=False, status="max_iter"),
    ]


def test_two_optima_a_near_duplicate_and_a_failed_case():
    cl = cluster_optima(_multistart(), NAMES)
    assert [o["rank"] for o in cl["optima"]] == [1, 2]
    a, b = cl["optima"]
    assert (a["mass_kg"], a["design_mm"], a["count"], a["starts"], a["keys"]) == (1.1859, [44.40, 31.71], 1, [2], ["k2"])
    assert (b["mass_kg"], b["design_mm"], b["count"], b["starts"], b["keys"]) == (1.2009, [45.31, 32.26], 2, [0, 1],
                                                                                 ["k0", "k1"])
    assert b["kkt_stationarity"] == 1.2e-7 and b["kkt_stationarity_max"] == 3.0e-6     # lightest's, worst's
    assert b["mass_spread_kg"] == pytest.approx(5e-5, abs=1e-15)
    assert b["max_constraint_mm"] == 1.0
    assert cl["assignment"] == {"k0": 2, "k1": 2, "k2": 1}
    assert cl["not_converged"] == ["k3"]


def test_clustering_tolerances_are_each_a_boundary():
    """0.39 mm apart (0.975 % of the range) joins, 0.41 mm (1.025 %) does not; so does the mass at 1e-3."""
    base = _row("a", start=0, mass=1.0, design=(40.0, 30.0))
    assert len(cluster_optima([base, _row("b", start=1, mass=1.0, design=(40.39, 30.0))], NAMES)["optima"]) == 1
    assert len(cluster_optima([base, _row("b", start=1, mass=1.0, design=(40.41, 30.0))], NAMES)["optima"]) == 2
    assert len(cluster_optima([base, _row("b", start=1, mass=1.0009, design=(40.0, 30.0))], NAMES)["optima"]) == 1
    assert len(cluster_optima([base, _row("b", start=1, mass=1.0011, design=(40.0, 30.0))], NAMES)["optima"]) == 2


def test_single_linkage_chains_neighbours():
    """a-b and b-c within 0.4 mm, a-c 0.6 mm apart: one optimum (connected groups)."""
    rows = [_row("a", start=0, design=(40.0, 30.0)), _row("b", start=1, design=(40.3, 30.0)),
            _row("c", start=2, design=(40.6, 30.0))]
    cl = cluster_optima(rows, NAMES)
    assert len(cl["optima"]) == 1 and cl["optima"][0]["count"] == 3
    hub_first = [rows[1], rows[0], rows[2]]           # the middle design joins both others, in the first row
    assert [o["count"] for o in cluster_optima(hub_first, NAMES)["optima"]] == [3]


def test_no_converged_start():
    rows = [_row("a", start=0, success=False, status="error"), _row("b", start=1, success=False)]
    assert cluster_optima(rows, NAMES) == {"optima": [], "assignment": {}, "not_converged": ["a", "b"]}


def test_group_key_and_design_of():
    row = _row("k", start=4, design=(41.0, 29.5), start_design=(22.0, 58.0), formulation="eq23", method="eqsl",
               limit=2e-3)
    assert group_key(row, ["limit"]) == ("eq23", "eqsl", 2e-3)
    assert group_key(row, []) == ("eq23", "eqsl")
    assert design_of(row, NAMES).tolist() == [41.0, 29.5]
    assert design_of(row, NAMES, prefix="start_").tolist() == [22.0, 58.0]


def test_multistart_groups_split_by_formulation_method_and_sweep_and_skip_design0():
    rows = _multistart() + [_row("e0", start=0, formulation="eq23", mass=1.39, design=(48.66, 34.82)),
                            _row("d0", start=-1, method="eqsl")]          # design0 only: no multi-start
    groups = multistart_groups(rows, [_case()])
    assert [(k, [r["key"] for r in g]) for k, g, _ in groups] == [
        (("eq22", "nested"), ["k0", "k1", "k2", "k3"]), (("eq23", "nested"), ["e0"])]
    assert [len(cl["optima"]) for _, _, cl in groups] == [2, 1]


# -- a sweep of the limit: best per point, the mass gaps, the Pareto front ----------------------------

def _sweep_rows():
    r = []
    for i, (lim, me, mn, ms) in enumerate([(0.5e-3, 2.0, 1.9, 1.95), (1e-3, 1.2, 1.18, 1.17), (2e-3, 0.8, 0.79, 0.78)]):
        r += [_row(f"e{i}", method="eqsl", mass=me, limit=lim),
              _row(f"n{i}", method="nested", mass=mn, limit=lim),
              _row(f"s{i}", method="simultaneous", mass=ms, limit=lim)]
    r += [_row("n9", method="nested", mass=1.25, limit=1e-3),                   # heavier duplicate: not the best
          _row("n8", method="nested", mass=0.5, limit=2e-3, success=False),     # lighter but failed: ignored
          _row("e8", method="eqsl", mass=3.0, limit=4e-3, success=False),       # EQSL failed at 4 mm: no gap there
          _row("n7", method="nested", mass=0.6, limit=4e-3)]
    return r


def test_best_per_point_takes_the_lightest_successful_row():
    best = best_per_point(_sweep_rows(), ["limit"])
    assert sorted(best) == [("eq22", "eqsl"), ("eq22", "nested"), ("eq22", "simultaneous")]
    assert {p: r["key"] for p, r in best["eq22", "nested"].items()} == {(0.5e-3,): "n0", (1e-3,): "n1", (2e-3,): "n2",
                                                                      (4e-3,): "n7"}
    assert sorted(best["eq22", "eqsl"]) == [(0.5e-3,), (1e-3,), (2e-3,)]


def test_mass_gaps_eqsl_minus_each_integrated_method_at_common_points():
    gaps = mass_gaps(_sweep_rows(), ["limit"])
    expected = [("eq22", "nested", (0.5e-3,), 2.0, 1.9, 0.1), ("eq22", "nested", (1e-3,), 1.2, 1.18, 0.02),
                ("eq22", "nested", (2e-3,), 0.8, 0.79, 0.01),
                ("eq22", "simultaneous", (0.5e-3,), 2.0, 1.95, 0.05), ("eq22", "simultaneous", (1e-3,), 1.2, 1.17, 0.03),
                ("eq22", "simultaneous", (2e-3,), 0.8, 0.78, 0.02)]
    assert [g[:5] for g in gaps] == [e[:5] for e in expected]
    assert [g[5] for g in gaps] == pytest.approx([e[5] for e in expected], abs=1e-12)


def _capture(monkeypatch):
    """Record every figure's labelled lines, per axes, as {label: (x, y)}, when study_plots saves it."""
    from casmbs.report import study_plots

    drawn = []
    save = study_plots._save

    def record(fig, path):
        drawn.append([{ln.get_label(): (list(ln.get_xdata()), list(ln.get_ydata())) for ln in ax.get_lines()
                       if not ln.get_label().startswith("_")} for ax in fig.axes])
        return save(fig, path)

    monkeypatch.setattr(study_plots, "_save", record)
    return study_plots, drawn


def test_pareto_front_points(tmp_path, monkeypatch):
    """The front's curves are the best masses against the limit in mm; the gap panel is 100 gap / m_integrated."""
    study_plots, drawn = _capture(monkeypatch)
    rows = _sweep_rows()
    paths = study_plots.pareto(tmp_path, best_per_point(rows, ["limit"]), mass_gaps(rows, ["limit"]), ["limit"])
    assert [p.name for p in paths] == ["study_pareto.png"] and paths[0].is_file()
    front, gap = drawn[0]
    assert set(front) == {"eqsl / eq22", "nested / eq22", "simultaneous / eq22"}
    x, y = front["nested / eq22"]
    assert x == pytest.approx([0.5, 1.0, 2.0, 4.0]) and y == [1.9, 1.18, 0.79, 0.6]
    assert front["eqsl / eq22"] == (pytest.approx([0.5, 1.0, 2.0]), [2.0, 1.2, 0.8])
    x, y = gap["eqsl - nested, eq22"]
    assert x == pytest.approx([0.5, 1.0, 2.0])
    assert y == pytest.approx([100 * 0.1 / 1.9, 100 * 0.02 / 1.18, 100 * 0.01 / 0.79])
    assert gap["eqsl - simultaneous, eq22"][1] == pytest.approx([100 * 0.05 / 1.95, 100 * 0.03 / 1.17, 100 * 0.02 / 0.78])


# -- study.md ------------------------------------------------------------------------------------------

def test_study_md_multistart_numbers(tmp_path):
    rows = _multistart()
    text = write_summary(tmp_path, rows, [_case(start=k) for k in range(4)], title="ms", figures=False).read_text()
    lines = text.splitlines()
    assert "- cases: 4, in the table: 4, succeeded: 3, not successful: 1 (of which raised: 0)" in lines
    assert "### nested / eq22" in lines
    assert "| 1 | 1.18590 | d1 44.40, d2 31.71 mm | 1 (2) | 8.00e-09 | 1.0000 |" in lines
    assert "| 2 | 1.20090 | d1 45.31, d2 32.26 mm | 2 (0, 1) | 1.20e-07 | 1.0000 |" in lines
    assert ("Lightest: optimum 1, 1.18590 kg at d1 44.40, d2 31.71 mm, reached from 1 of 4 starts; 2 distinct "
            "optima; 1 starts did not converge.") in lines
    assert "| 3 | k3 | nested / eq22 | max_iter |  |" in lines
    assert "4 start designs per group" in text


def test_study_md_sweep_numbers_and_figures(tmp_path):
    rows = _sweep_rows()
    cases = [_case(method=m, start=None, sweep=(("limit", 1e-3),)) for m in ("eqsl", "nested", "simultaneous")]
    text = write_summary(tmp_path, rows, cases).read_text()
    lines = text.splitlines()
    assert "| limit [mm] | eqsl / eq22 | nested / eq22 | simultaneous / eq22 |" in lines
    assert "| 0.5 | 2.00000 | 1.90000 | 1.95000 |" in lines
    assert "| 1 | 1.20000 | 1.18000 | 1.17000 |" in lines
    assert "| 4 | - | 0.60000 | - |" in lines
    assert "| eq22 | nested | 0.5 | 2.00000 | 1.90000 | +0.10000 | +5.26 |" in lines          # 0.1 / 1.9
    assert "| eq22 | simultaneous | 2 | 0.80000 | 0.78000 | +0.02000 | +2.56 |" in lines     # 0.02 / 0.78
    assert sum(ln.startswith("| eq22 | ") for ln in lines) == 6
    assert "## Multi-start" not in text
    assert "![study_pareto](study_pareto.png)" in lines and (tmp_path / "study_pareto.png").is_file()


# -- two sweep axes, and the multi-start landscape ----------------------------------------------------

def _grid_rows():
    """A 2 x 2 grid limit x mass_tip for nested; mass = 1 / limit_mm + 0.1 mass_tip (hand-made)."""
    return [_row(f"n{i}", method="nested", mass=1.0 / (1e3 * lim) + 0.1 * mt, limit=lim, mass_tip=mt)
            for i, (lim, mt) in enumerate([(1e-3, 1.0), (1e-3, 2.0), (2e-3, 1.0), (2e-3, 2.0)])]


def test_two_axis_sweep_curves_per_value_of_the_other_axis(tmp_path, monkeypatch):
    study_plots, drawn = _capture(monkeypatch)
    sweep = ["limit", "mass_tip"]
    best = best_per_point(_grid_rows(), sweep)
    study_plots.pareto(tmp_path, best, [], sweep)
    study_plots.sweeps(tmp_path, best, sweep)
    (front,), (along,) = drawn
    assert front == {"nested / eq22, mass_tip=1": (pytest.approx([1.0, 2.0]), pytest.approx([1.1, 0.6])),
                     "nested / eq22, mass_tip=2": (pytest.approx([1.0, 2.0]), pytest.approx([1.2, 0.7]))}
    assert along == {"nested / eq22, limit=0.001": ([1.0, 2.0], pytest.approx([1.1, 1.2])),
                     "nested / eq22, limit=0.002": ([1.0, 2.0], pytest.approx([0.6, 0.7]))}
    assert (tmp_path / "study_sweep_mass_tip.png").is_file()


def test_landscape_puts_each_optimum_at_its_design(tmp_path, monkeypatch):
    study_plots, drawn = _capture(monkeypatch)
    rows = _multistart()
    study_plots.landscape(tmp_path, [(("eq22", "nested"), rows, cluster_optima(rows, NAMES))], NAMES)
    starts, masses = drawn[0]
    assert starts == {"optimum 1: 1.1859 kg": ([44.40], [31.71]), "optimum 2: 1.2009 kg": ([45.31], [32.26])}
    assert (tmp_path / "study_landscape_nested_eq22.png").is_file()


def test_study_md_two_axis_sweep(tmp_path):
    sweep = (("limit", 1e-3), ("mass_tip", 1.0))
    text = write_summary(tmp_path, _grid_rows(), [_case(start=None, sweep=sweep)], figures=False).read_text()
    lines = text.splitlines()
    assert "| limit [mm] | mass_tip | nested / eq22 |" in lines
    assert ["| 1 | 1 | 1.10000 |", "| 1 | 2 | 1.20000 |", "| 2 | 1 | 0.60000 |", "| 2 | 2 | 0.70000 |"] == \
        [ln for ln in lines if ln[:4] in ("| 1 ", "| 2 ")]
    assert "Mass gap" not in text                # no EQSL in the study
