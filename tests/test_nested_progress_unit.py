"""The nested method's progress line names the constraint's unit: mm for a deflection, (ratio) for a
design-dependent measure (a stress ratio used to print as "1000.00000 mm")."""
from types import SimpleNamespace

import numpy as np

from casmbs.methods.nested_model import Recorder


class _Hooks:
    def __init__(self):
        self.lines, self.entries = [], []

    def record(self, entry):
        self.entries.append(entry)

    def progress(self, line):
        self.lines.append(line)


def _model(uses_design: bool, limit: float):
    ev = SimpleNamespace(form=SimpleNamespace(uses_design=uses_design), counts={"simulations": 3,
                         "sensitivity_evaluations": 1})
    return SimpleNamespace(ev=ev, limit=limit, design=lambda x: np.asarray(x), mass=lambda d: 1.25)


def _line(uses_design: bool, limit: float, g: float):
    hooks = _Hooks()
    rec = Recorder(_model(uses_design, limit), hooks, "nested", 0.0)
    rec([0.04, 0.03], [g])
    return hooks.lines[0], hooks.entries[0]


def test_deflection_in_mm():
    line, entry = _line(False, 1e-3, 0.98)
    assert "max constraint 0.98000 mm" in line
    assert entry["max_constraint_mm"] == 0.98


def test_ratio_is_not_printed_as_mm():
    line, entry = _line(True, 1.0, 0.99)
    assert "max constraint 0.99000 (ratio)" in line and " mm" not in line
    assert entry["max_constraint_mm"] == 990.0     # the stored field keeps its documented meaning
