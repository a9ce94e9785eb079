"""problems/slider_crank.py against the independent Exudyn model of scripts/exudyn_slider_crank.py.

Short horizon (SMALL: h = 2e-4 s, 0.02 s, instants every 2 ms), the 8 mm start design. The
full-horizon table (three designs, n_sub = 2 and 4) is printed by the script's main.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import ROOT

pytest.importorskip("exudyn", reason="the independent Exudyn model needs the test or bench extra (exudyn)")
sys.path.insert(0, str(ROOT / "scripts"))
import exudyn_slider_crank as ex  # noqa: E402

SHORT = {"h": 2e-4, "t_end": 0.02, "output_dt": 2e-3}
DESIGN = [0.008, 0.008]


def _pair(n_sub=2, drive="constant", T_ramp=0.05):
    r = ex.simulate_exudyn(DESIGN, n_sub=n_sub, drive=drive, T_ramp=T_ramp, **SHORT)
    c = ex.casmbs_run(DESIGN, n_sub=n_sub, drive=drive, T_ramp=T_ramp, **SHORT)
    return c, r


def _elastic_parts_agree(c, r, drive, T_ramp):
    """Slider x and rod angle at t_end: casmbs - Exudyn within 1 % of the elastic part (flexible -
    rigid, ~7e-6 m and ~2e-6 rad here; the rigid motion is the same closed form in both)."""
    _, C, phi2, _ = ex.rigid_state(ex.crank_angle(SHORT["t_end"], drive, T_ramp)[0])
    for key, rigid in (("x_slider", C[0]), ("rod_angle", phi2)):
        elastic = r[key][-1] - rigid
        assert abs(elastic) > 1e-6
        assert abs(c[key] - r[key][-1]) < 0.01 * abs(elastic), key


def test_rigid_start_max_measure_within_1_percent():
    """Constant drive, rigid start: max |dmid| casmbs 1.6478 mm, Exudyn 1.6385 mm (0.57 %) at n_sub = 2;
    the two discretisations close in from both sides (n_sub = 4: 0.16 %, 8: 0.06 %)."""
    c, r = _pair(n_sub=2)
    e = float(r["measure"].max())
    assert r["constraint_error_max"] < 1e-12               # B on its circle, C on the x axis
    assert c["max"] == pytest.approx(e, rel=0.01)
    assert c["t_max"] == pytest.approx(float(r["instants"][np.argmax(r["measure"])]))
    _elastic_parts_agree(c, r, "constant", 0.05)
    c4, r4 = _pair(n_sub=4)
    assert abs(c4["max"] / float(r4["measure"].max()) - 1) < 0.5 * abs(c["max"] / e - 1)


def test_ramp_drive_max_measure_within_1_percent():
    """Run-up drive (T = 0.01 s) from static equilibrium: measured 1.9018 / 1.9015 mm (0.02 %)."""
    T = 0.01
    c, r = _pair(n_sub=2, drive="ramp", T_ramp=T)
    assert c["max"] == pytest.approx(float(r["measure"].max()), rel=0.01)
    _elastic_parts_agree(c, r, "ramp", T)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="drive"):
        ex.simulate_exudyn(DESIGN, drive="sine")
    with pytest.raises(ValueError, match="design_m"):
        ex.simulate_exudyn([0.008])
    with pytest.raises(ValueError, match="n_design x n_sub"):
        ex.simulate_exudyn([0.008, 0.008, 0.008], n_sub=1)
