"""The mass of a design on a design mesh finer than the beams against its design elements' own (casmbs/design/subelements.py).

The beams carry the tube of the mean of their K filtered diameters and walls; its mass differs from the sum of
the K design elements' tubes by ``pi (cov_e(t, d) - var_e(t))`` per beam. This script reads a result of
``problems/robot_2dof.py`` with ``design_per_element`` K > 1 and ``wall_design`` and prints, per link, the
relative difference (``subelements.subelement_mass_gap``) at its design, and the largest spread of the filtered
diameter and wall within one beam (mm)::

    PYTHONPATH=$PWD python scripts/design_mesh_gap.py RESULT.json --design-elements 500 --per-element 10 \\
        --radius 0.01
"""
from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> int:
    from casmbs.design.filters import uniform_arc_filter
    from casmbs.design.subelements import subelement_mass_gap

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result")
    ap.add_argument("--design-elements", type=int, required=True, help="beams per link")
    ap.add_argument("--per-element", type=int, required=True, help="design elements per beam (K)")
    ap.add_argument("--radius", type=float, required=True, help="filter radius, m")
    ap.add_argument("--link-length", type=float, default=0.6, help="m")
    args = ap.parse_args()
    res = json.load(open(args.result))
    design = res["design_mm"] if "design_mm" in res else res["design"]      # {name: mm}, declared order
    values = np.array(list(design.values()) if isinstance(design, dict) else design, dtype=float) * 1e-3
    n, K = args.design_elements, args.per_element
    per_link = n * K
    if values.size != 4 * per_link:
        raise SystemExit(f"expected {4 * per_link} design values (diameters and walls of 2 links), got {values.size}")
    W = uniform_arc_filter("link", per_link, args.link_length, args.radius).matrix()
    for link in range(2):
        d = W @ values[link * per_link:(link + 1) * per_link]
        t = W @ values[2 * per_link + link * per_link:2 * per_link + (link + 1) * per_link]
        spread = lambda x: float(np.max(np.ptp(x.reshape(n, K), axis=1)) * 1e3)  # noqa: E731
        print(f"link {link + 1}: mass of the mean sections / the design elements' - 1 = "
              f"{subelement_mass_gap(d, t, n, K):+.3e}; largest spread within a beam: diameter "
              f"{spread(d):.4f} mm, wall {spread(t):.4f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
