"""problems/robot_2dof.py declares its PARAMS checks (casmbs.design.params.ParamChecks): a bad option is
refused naming the option and the value, before the rigid reference or the model is built."""
import importlib.util
from pathlib import Path

import pytest

from casmbs.design.params import ParamChecks
from casmbs.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot():
    spec = importlib.util.spec_from_file_location("_p_robot_2dof_params", ROOT / "problems" / "robot_2dof.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def nothing_built(robot, monkeypatch):
    """Fail the test if build() gets past its checks: the rigid reference is the first thing it computes."""
    def refuse(p):
        raise AssertionError("build() went past its checks")
    monkeypatch.setattr(robot, "rigid_angles", refuse)
    return robot


def test_the_checks_are_declared_and_the_defaults_pass(robot):
    assert isinstance(robot.CHECKS, ParamChecks) and isinstance(robot.WALL_CHECKS, ParamChecks)
    robot.CHECKS.check(robot.PARAMS)
    robot.WALL_CHECKS.check(robot.PARAMS)


@pytest.mark.parametrize("overrides, text", [
    ({"link_length": -1.0}, "option 'link_length': must be > 0, got -1.0"),
    ({"h": True}, "option 'h': must be > 0, got True"),                  # a bool is not a step (was accepted)
    ({"mass_tip": -1.0}, "option 'mass_tip': must be >= 0, got -1.0"),  # (was refused later, as a point mass)
    ({"theta2_reading": "cw"}, "option 'theta2_reading': must be one of ('clockwise', 'counterclockwise', "
                               "'absolute'), got 'cw'"),
    ({"n_sub": 0}, "option 'n_sub': must be an integer >= 1, got 0"),
    ({"design_elements": 1.5}, "option 'design_elements': must be an integer >= 1, got 1.5"),
    ({"rho_inf": 1.5}, "option 'rho_inf': must be in [0, 1], got 1.5"),
    ({"d0": 0.07}, "option 'd0': must lie in [d_min, d_max] = [0.02, 0.06], got 0.07"),
    ({"wall_design": True, "t0": 0.0095}, "option 't0': must lie in [t_min, t_max] = [0.001, 0.009], got 0.0095"),
    ({"wall_design": True, "t_min": -0.001}, "option 't_min': must be > 0, got -0.001"),
    ({"wall_design": True, "t_max": 0.012}, "option 't_max': must be < d_min / 2 = 0.01 m"),
    ({"allowable": -1.0}, "option 'allowable': must be a stress > 0 Pa or None, got -1.0"),
    ({"allowable_shear": 1e6}, "option 'allowable_shear': 1000000.0 Pa needs the option 'allowable'"),
    ({"filter_radius": 0.7}, "option 'filter_radius': must lie in [0, 0.6] m (the link length), got 0.7"),
])
def test_a_bad_option_is_refused_by_name_and_value_before_any_build(nothing_built, overrides, text):
    with pytest.raises(InputError) as err:
        nothing_built.build(**overrides)
    assert str(err.value).startswith(text), str(err.value)


class _PastTheChecks(Exception):
    pass


def test_the_wall_checks_apply_only_with_wall_design(robot, monkeypatch):
    """A bad t0 is unused without wall_design (the TubeSection has no wall variable): not refused."""
    def reached(p):
        raise _PastTheChecks(p["t0"])
    monkeypatch.setattr(robot, "rigid_angles", reached)
    with pytest.raises(_PastTheChecks, match="-1.0"):
        robot.build(t0=-1.0)
