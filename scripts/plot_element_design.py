"""Optimal outer diameter and wall along each link, from solve results (casmbs.report.design_plots).

    python scripts/plot_element_design.py --result "40 variables, eq22=out/eq22_40" \
        --result "40 variables, eq22 + stress=out/eqs_40" \
        --design "4 variables (1.2009 kg)=45.31,32.26,37.90,26.73" --out docs/figures/robot_elements.png

``--result LABEL=DIR``: a ``casmbs solve`` output folder (its result.json: the design and the
problem's params, from which the problem is rebuilt). ``--design LABEL=v1,v2,...``: a design in
the declared order and each variable's unit, of the problem at its defaults. The first case
fixes the panels (bodies and section parameters).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from casmbs.design.problem import load_problem_module  # noqa: E402
from casmbs.errors import InputError  # noqa: E402
from casmbs.report.design_plots import plot_section_profiles  # noqa: E402


def _split(text: str, what: str) -> tuple:
    label, sep, value = text.rpartition("=")
    if not sep or not label:
        raise InputError(f"{what}: expected LABEL=VALUE, got {text!r}")
    return label, value


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "robot_2dof.py"))
    ap.add_argument("--result", action="append", default=[], help="LABEL=DIR of a casmbs solve")
    ap.add_argument("--design", action="append", default=[], help="LABEL=v1,v2,... (default problem, units)")
    ap.add_argument("--title", default="")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    mod = load_problem_module(args.problem)
    cases = []
    for text in args.result:
        label, folder = _split(text, "--result")
        data = json.loads((Path(folder) / "result.json").read_text())
        params = {k: v for k, v in data["problem"]["params"].items() if k in mod.PARAMS and v != mod.PARAMS[k]}
        cases.append((f"{label} ({data['mass_kg']:.4f} kg)", mod.build(**params), np.asarray(data["design_si"])))
    for text in args.design:
        label, values = _split(text, "--design")
        pb = mod.build()
        cases.append((label, pb, pb.unit_factors * np.array([float(v) for v in values.split(",")])))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    plot_section_profiles(args.out, cases, args.title)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
