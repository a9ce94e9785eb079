"""Units of ``PARAMS`` entries as a problem file declares them, and swept values read in them.

A problem file declares the unit of a ``PARAMS`` entry in the comment after it::

    PARAMS = {
        "h": 5e-4,            # s
        "limit": 1e-3,        # m
        "E": 72e9,            # Pa
    }

The unit is the comment's first word (up to a space, comma or semicolon) where it is one
of :data:`UNITS`; any other comment, or none, declares no unit. A value given with a unit
(``limit=0.5mm``) is converted to the entry's declared unit,
``value_declared = value * factor(given) / factor(declared)``, and refused when the two
units measure different quantities (``1kg`` for a length) or when the entry declares none.
"""
from __future__ import annotations

import ast
import io
import math
import re
import tokenize
from pathlib import Path

from ..errors import InputError

#: unit -> (quantity, SI factor)
UNITS = {
    "m": ("length", 1.0), "cm": ("length", 1e-2), "mm": ("length", 1e-3), "um": ("length", 1e-6),
    "s": ("time", 1.0), "ms": ("time", 1e-3),
    "kg": ("mass", 1.0), "g": ("mass", 1e-3),
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180),
    "Pa": ("stress", 1.0), "kPa": ("stress", 1e3), "MPa": ("stress", 1e6), "GPa": ("stress", 1e9),
    "N": ("force", 1.0),
    "rad/s": ("angular velocity", 1.0), "m/s^2": ("acceleration", 1.0), "kg/m^3": ("density", 1.0),
    "-": ("ratio", 1.0),
}
_WORD = re.compile(r"#\s*([^\s,;]+)")


def declared_units(path) -> dict:
    """{PARAMS name: unit} of the problem file at ``path`` (see the module docstring)."""
    text = Path(path).read_text()
    comments = {}
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string
    out = {}
    for node in ast.parse(text).body:
        targets = (node.targets if isinstance(node, ast.Assign)
                   else [node.target] if isinstance(node, ast.AnnAssign) else [])
        if not any(isinstance(t, ast.Name) and t.id == "PARAMS" for t in targets):
            continue
        if not isinstance(node.value, ast.Dict):
            continue
        for key, value in zip(node.value.keys, node.value.values):
            if isinstance(key, ast.Constant) and isinstance(key.value, str):
                m = _WORD.match(comments.get(value.end_lineno, ""))
                if m and m.group(1) in UNITS:
                    out[key.value] = m.group(1)
    return out


def in_declared_unit(item: str, name: str, number: float, unit: str, declared: str | None) -> float:
    """``number`` given in ``unit`` ("" for none) as a value in ``name``'s ``declared`` unit (None: none);
    InputError naming ``item`` for an unknown unit, a unit of another quantity, or a unit on an entry
    that declares none."""
    if not unit:
        return number
    if unit not in UNITS:
        raise InputError(f"--sweep {item!r}: unknown unit {unit!r} (known: {', '.join(UNITS)})")
    if declared is None:
        raise InputError(f"--sweep {item!r}: {name!r} declares no unit in PARAMS (the comment after it), so "
                         f"{unit!r} cannot be checked; give plain numbers in its PARAMS unit")
    (have, f_given), (want, f_declared) = UNITS[unit], UNITS[declared]
    if have != want:
        raise InputError(f"--sweep {item!r}: {unit!r} is a unit of {have}, but {name!r} is a {want} "
                         f"(declared in {declared})")
    return number * f_given / f_declared
