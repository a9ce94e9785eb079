"""Optimization methods: :data:`METHODS`, the registry of the CLI's ``--method`` names.

Every method is one function with the same signature::

    solve(problem, formulation, design0, options, hooks) -> OptimizationResult

- ``problem``: the :class:`casmbs.design.problem.DesignProblem`;
- ``formulation``: a formulation's name, or the formulation resolved once
  (:meth:`~casmbs.design.problem.DesignProblem.resolve`, :mod:`casmbs.design.formulation`);
- ``design0``: the start design (n_design,), SI (m for the tubes);
- ``options``: the ``--solver-option`` strings ``{name: value}``, read by the method's declared options
  (:mod:`casmbs.methods.options`; ``casmbs options METHOD`` lists them);
- ``hooks``: ``progress(message: str)`` and ``record(entry: dict)``, one history entry per iterate
  (:class:`casmbs.report.solve_job.Hooks`);

and returns a :class:`casmbs.results.OptimizationResult` (a failure is ``success=False`` with its status and
message, not an exception). ``METHODS`` maps each name to ``module:function``; the modules are imported
only when their method is asked for (:func:`get_method`). The CLI's ``--method`` help and its check
(:func:`check_method`) read this registry, so a method registered here is a method of the CLI.
"""
from __future__ import annotations

import importlib

from ..errors import InputError

METHODS = {
    "simultaneous": "casmbs.methods.simultaneous:solve",
    "simultaneous-ipopt": "casmbs.methods.simultaneous:solve_ipopt",
    "nested": "casmbs.methods.nested:solve",
    "nested-fd": "casmbs.methods.nested:solve_fd",
    "eqsl": "casmbs.methods.eqsl:solve",
    "eqsl+nested": "casmbs.methods.eqsl.handover:solve",
    "eqsl-ffr": "casmbs.methods.eqsl.floating_frame:solve",
}


def check_method(name: str) -> str:
    """``name`` if it is registered in :data:`METHODS`, else an InputError naming it and the known ones."""
    if name not in METHODS:
        raise InputError(f"method: unknown {name!r}, expected one of {sorted(METHODS)}")
    return name


def get_method(name: str):
    """The ``solve`` function of the method ``name`` (its module imported now)."""
    mod, fn = METHODS[check_method(name)].split(":")
    return getattr(importlib.import_module(mod), fn)
