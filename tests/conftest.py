"""Shared fixtures: the robot problem file and small cantilever models built with casmbs itself.

Every model here is an ordinary :class:`casmbs.fem.model.Model`, assembled by
:func:`casmbs.fem.assembly.assemble`; there is no second beam implementation in the tests.
"""
from __future__ import annotations

import math
import signal
from pathlib import Path

import pytest

from casmbs.fem.model import Model
from casmbs.design.problem import load_problem_module
from casmbs.fem.sections import Material, TubeSection

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILE = ROOT / "problems" / "robot_2dof.py"

#: the robot's tube (paper section 8): aluminium, E [Pa], nu [-], rho [kg/m^3]
ALUMINIUM = Material(E=72e9, nu=0.3, rho=2700.0)
#: a robot link: length [m] and start outer diameter [m]
LINK_LENGTH = 0.6
TUBE_D = 0.05


@pytest.fixture(autouse=True)
def _signal_handlers_restored():
    """Every test starts with a fresh interpreter's SIGINT and SIGTERM handlers, and the process's are put back
    after it: a handler left behind (``casmbs.cli.main`` ignores a second signal while it exits; a study's
    worker plugin ignores SIGINT) must not reach a later test in the same worker process, nor a subprocess it
    starts, which inherits an ignored signal (with pytest-xdist the files' order on a worker is not the
    alphabetical one; two signal tests failed that way)."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)      # Python's own, as in a fresh interpreter
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    for s, handler in saved.items():
        if signal.getsignal(s) is not handler:
            signal.signal(s, handler)


def cantilever_model(n_el: int, *, length: float = LINK_LENGTH, material: Material = ALUMINIUM,
                     shear_factor: float | None = None, tip_mass: float = 0.0,
                     gravity: tuple = (0.0, -9.81), root_rotation=None, tip_rotation=None,
                     angle: float = 0.0, origin: tuple = (0.0, 0.0), clamp_root: bool = True) -> Model:
    """A straight tube of ``n_el`` equal beams from ``origin`` at ``angle`` (rad), nodes N0..Nn.

    One design variable ``d`` (outer diameter, m) for every beam. The root N0 is
    pinned to the ground; with ``clamp_root`` its rotation is prescribed as well
    (``root_rotation(t)``, default: held at ``angle``), which makes a cantilever.
    ``tip_rotation(t)`` (optional) prescribes the absolute rotation of the tip node.
    """
    section = TubeSection(material, 0.1, shear_factor)
    model = Model(gravity=gravity)
    model.add_design_variable("d")
    c, s = math.cos(angle), math.sin(angle)
    for i in range(n_el + 1):
        r = length * i / n_el
        model.add_node(f"N{i}", origin[0] + r * c, origin[1] + r * s, angle)
    for i in range(n_el):
        model.add_beam(f"e{i}", f"N{i}", f"N{i + 1}", section, design="d")
    if tip_mass:
        model.add_point_mass("tip", f"N{n_el}", tip_mass)
    model.pin_ground("N0")
    if clamp_root:
        model.prescribe_rotation("N0", root_rotation or (lambda t: angle + 0 * t))
    if tip_rotation is not None:
        model.prescribe_rotation(f"N{n_el}", tip_rotation)
    return model


@pytest.fixture(scope="session")
def robot():
    """The robot problem module (problems/robot_2dof.py)."""
    return load_problem_module(str(ROBOT_FILE))


@pytest.fixture(scope="session")
def cantilever():
    """Factory of cantilever models, see :func:`cantilever_model`."""
    return cantilever_model


@pytest.fixture(scope="session")
def robot_file() -> Path:
    """Absolute path of problems/robot_2dof.py."""
    return ROBOT_FILE


@pytest.fixture(scope="module")
def small(robot):
    """The robot problem's SMALL variant, built once per test module."""
    return robot.build(**robot.SMALL)


def empty_compile_cache(tmp_path_factory, cflags: str | None = None):
    """A module fixture's body: a new, empty compile cache (``CASMBS_CACHE``), compiling as by default (no
    ``CASMBS_COMPILE``, no ``CC``), with ``CASMBS_CFLAGS=cflags`` when given; yields the folder."""
    folder = tmp_path_factory.mktemp("casmbs_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CASMBS_CACHE", str(folder))
        if cflags is not None:
            mp.setenv("CASMBS_CFLAGS", cflags)
        mp.delenv("CASMBS_COMPILE", raising=False)
        mp.delenv("CC", raising=False)
        yield folder
