"""The distance joint (casmbs.fem.joints.Distance): its row, validation, and closed-form motions.

Closed form: a slider of mass m on a frictionless horizontal ground line (y = 0), pulled by a
cylinder from the ground point (0, H) with the prescribed length L(t). Its position is fixed by
the kinematics alone, x(t) = sqrt(L^2 - H^2), and its x-equation m x'' + lam Phi_x = 0 with
Phi_x = x / L gives the cylinder's force lam = -m x'' L / x (gravity acts on y only, which the line
carries).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casmbs.dynamics.rigid import solve_rigid
from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.joints import Distance
from casmbs.fem.model import Model, Node

NODES = {"A": Node("A", 0.0, 0.0), "B": Node("B", 0.3, 0.4)}
MASS, H = 2.0, 0.3                        # kg, m
L0, AMP, OMEGA = 0.5, 0.1, 8.0            # m, m, rad/s: L(t) = L0 + AMP (1 - cos(OMEGA t))


def length(t):
    return L0 + AMP * (1 - ca.cos(OMEGA * t))


def _x(t):
    L = L0 + AMP * (1 - np.cos(OMEGA * t))
    return np.sqrt(L**2 - H**2)


def _row(joint, X, t=0.0):
    j = joint.bind(NODES)
    return float(ca.evalf(ca.vertcat(*j.residual([tuple(ca.DM(v) for v in x) for x in X], ca.DM(t)))))


def test_row_in_metres_with_a_unit_gradient_on_the_constraint():
    j = Distance("A", "B", 0.5)
    assert j.rows == 1 and not j.linear and j.nodes == ("A", "B")
    assert _row(j, [(0, 0, 0), (0.3, 0.4, 0)]) == pytest.approx(0.0, abs=1e-16)
    # (|d|^2 - L^2) / (2 L): |d| = 0.6 -> (0.36 - 0.25) / 1.0
    assert _row(j, [(0, 0, 0), (0.6, 0.0, 0)]) == pytest.approx(0.11, abs=1e-15)
    q = ca.SX.sym("q", 6)
    phi = ca.vertcat(*j.residual([tuple(q[:3].nz), tuple(q[3:].nz)], 0.0))
    g = np.asarray(ca.Function("g", [q], [ca.jacobian(phi, q)])([0, 0, 0.2, 0.3, 0.4, -1.0])).ravel()
    assert g == pytest.approx([-0.6, -0.8, 0, 0.6, 0.8, 0], abs=1e-15)       # -e, +e: unit entries
    ground = Distance((1.0, 2.0), "B", lambda t: 0.5 + t)
    assert ground.nodes == ("B",) and ground.name == "distance(ground,B)"
    assert _row(ground, [(1.0, 2.0 + 0.75, 0)], t=0.25) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("joint, text", [
    (Distance("A", "B", 0.0), "length must be > 0 m, got 0.0"),
    (Distance("A", "B", -1.0), "length must be > 0 m, got -1.0"),
    (Distance("A", "B", lambda t: -0.1 + t), "length must be > 0 m, got -0.1 m at t = 0 s"),
    (Distance("A", "B", "long"), "length must be a number (m) or a callable f(t), got 'long'"),
    (Distance("A", "Z", 0.5), "unknown node 'Z'"),
    (Distance((0.0, 0.0), (1.0, 0.0), 0.5), "couples two ground points"),
    (Distance((0.0, 0.0), "A", 0.5), "its points coincide at the reference configuration (0.0, 0.0) m"),
    (Distance("A", (1.0, "x"), 0.5), "ground point b must be 2 numbers (m), got (1.0, 'x')"),
    (Distance("A", "B", lambda t: ca.vertcat(t, t)), "must return a CasADi scalar"),
])
def test_bad_input_is_named_before_any_build(joint, text):
    with pytest.raises(InputError) as err:
        joint.validate(NODES)
    assert joint.name in str(err.value) and text in str(err.value)


def test_redundant_distance_is_named_by_validate():
    m = Model(gravity=(0.0, 0.0))
    m.add_node("S", 0.4, 0.0)
    m.add_point_mass("m", "S", 1.0, 1e-3)
    m.pin_ground("S")
    m.distance((0.0, H), "S", 0.5, name="rod")
    with pytest.raises(InputError, match=r"\['pin_ground\(S\)', 'rod'\]: redundant constraints"):
        m.validate()


def slider_model(L=length) -> Model:
    m = Model(gravity=(0.0, -9.81))
    m.add_node("S", float(_x(0.0)), 0.0)
    m.add_point_mass("slider", "S", MASS)
    m.prismatic("S", (1.0, 0.0), lock_rotation=True)
    m.distance((0.0, H), "S", L, name="cylinder")
    return m


def test_slider_pulled_by_a_cylinder_matches_the_closed_form():
    """Positions to the Newton tolerance at every step (measured 2.7e-14 and 1.1e-13 m); the force to
    O(h^2): measured max error 7.6e-5 of its peak at h = 2e-3 s, 1.9e-5 at 1e-3 s (ratio 3.98)."""
    errs = []
    for h in (2e-3, 1e-3):
        t = uniform_grid(h, 0.4)
        traj = Simulator(assemble(slider_model()), t, rho_inf=0.8, compile=False).run([])
        x = traj.dof("S.x")
        assert np.abs(x - _x(t)).max() < 1e-12
        assert np.abs(traj.dof("S.y")).max() < 1e-14
        L = L0 + AMP * (1 - np.cos(OMEGA * t))
        Ld, Ldd = AMP * OMEGA * np.sin(OMEGA * t), AMP * OMEGA**2 * np.cos(OMEGA * t)
        xdd = (L * Ldd + Ld**2) / x - (L * Ld) ** 2 / x**3        # d^2/dt^2 sqrt(L^2 - H^2)
        lam_exact = -MASS * xdd * L / x
        k = traj.lam.shape[1] - 1                                     # the cylinder is the last row
        errs.append(np.abs(traj.lam[:, k] - lam_exact).max() / np.abs(lam_exact).max())
    assert errs[0] < 2e-4
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.15)          # second order


def test_rigid_reference_follows_the_cylinder():
    t = np.linspace(0.0, 0.4, 21)
    rig = solve_rigid(slider_model(), t)
    assert np.abs(rig.position("S")[:, 0] - _x(t)).max() < 1e-12
    Ld = AMP * OMEGA * np.sin(OMEGA * t)
    L = L0 + AMP * (1 - np.cos(OMEGA * t))
    assert np.abs(rig.velocity("S")[:, 0] - L * Ld / _x(t)).max() < 1e-10


def test_model_distance_convenience_equals_add_joint():
    a, b = slider_model(0.5), Model()
    assert a.constraints[-1] == Distance((0.0, H), "S", None, "cylinder")
    b.distance("P", [1.0, 2.0], 0.7)
    assert b.constraints[0].b == (1.0, 2.0) and b.constraints[0].name == "distance(P,ground)"
