"""Joints as classes (casmbs.fem.joints): residual equations, rows, linearity, validation, redundancy."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casmbs.dynamics.reduced import reduced_coordinates
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.joints import (GroundPin, PrescribedRelativeRotation, PrescribedRotation, PrescribedTranslation,
                               Prismatic, Revolute, Weld)
from casmbs.fem.model import Model, Node
from casmbs.fem.sections import Material, TubeSection

STEEL = TubeSection(Material(2e11, 0.3, 7850.0), 0.1)
NODES = {"A": Node("A", 1.0, 2.0, 0.3), "B": Node("B", 1.5, 2.0, -0.2)}


def _eval(joint, X, t=0.0):
    j = joint.bind(NODES)
    ts = ca.SX.sym("t")
    rows = j.residual([tuple(ca.SX(v) for v in x) for x in X], ts)
    assert len(rows) == j.rows
    return np.array([float(ca.evalf(ca.substitute(r, ts, t))) for r in rows])


def test_residual_equations_by_hand():
    assert _eval(GroundPin("A"), [(1.1, 1.7, 0.0)]) == pytest.approx([0.1, -0.3], abs=1e-15)
    assert _eval(GroundPin("A", point=(0.0, 0.0)), [(1.1, 1.7, 0.0)]) == pytest.approx([1.1, 1.7], abs=1e-15)
    assert _eval(Revolute("A", "B"), [(1.0, 2.0, 5.0), (0.5, 2.5, -1.0)]) == pytest.approx([0.5, -0.5], abs=1e-15)
    # weld: reference relative rotation theta_B0 - theta_A0 = -0.5 is kept
    assert _eval(Weld("A", "B"), [(1.0, 2.0, 1.0), (1.0, 2.0, 0.6)]) == pytest.approx([0, 0, 0.1], abs=1e-15)
    f = lambda t: 2.0 * t ** 2  # noqa: E731
    assert _eval(PrescribedRotation("A", f), [(0, 0, 0.7)], t=0.5) == pytest.approx([0.2], abs=1e-15)
    assert _eval(PrescribedRelativeRotation("A", "B", f), [(0, 0, 0.1), (0, 0, 0.7)], t=0.5) == \
        pytest.approx([0.1], abs=1e-15)
    # translation along (3, 4)/5 from the reference position (1, 2): displacement 1 m along the axis
    pt = PrescribedTranslation("A", lambda t: 1.0 + 0 * t, axis=(3.0, 4.0))
    assert _eval(pt, [(1.6, 2.8, 0.0)]) == pytest.approx([0.0], abs=1e-15)
    assert _eval(PrescribedTranslation("A", f, origin=(0.0, 0.0)), [(0.5, 9.0, 0.0)], t=0.5) == \
        pytest.approx([0.0], abs=1e-15)


def test_prismatic_ground_and_frame():
    # ground line through A's reference (1, 2) along (1, 1): normal distance of (2, 2) is -1/sqrt(2)
    assert _eval(Prismatic("A", (1.0, 1.0)), [(2.0, 2.0, 0.0)]) == pytest.approx([-1 / math.sqrt(2)], abs=1e-15)
    locked = Prismatic("B", (1.0, 0.0), lock_rotation=True)
    assert _eval(locked, [(7.0, 2.0, -0.2)]) == pytest.approx([0, 0], abs=1e-15)
    # line fixed in A's frame: move A and B rigidly (rotation a about A, B slides s along the turned axis)
    j = Prismatic("B", (1.0, 0.0), frame="A", lock_rotation=True)
    assert not j.linear and j.rows == 2
    a, s = 0.7, 0.25
    pA = np.array([3.0, -1.0])
    e = np.array([math.cos(a), math.sin(a)])
    pB = pA + (0.5 + s) * e
    assert _eval(j, [(pA[0], pA[1], 0.3 + a), (pB[0], pB[1], -0.2 + a)]) == pytest.approx([0, 0], abs=1e-14)
    n = np.array([-math.sin(a), math.cos(a)])
    off = pB + 0.01 * n
    assert _eval(j, [(pA[0], pA[1], 0.3 + a), (off[0], off[1], -0.2 + a + 0.02)]) == \
        pytest.approx([0.01, 0.02], abs=1e-14)


def _two_beams(extra):
    m = Model(gravity=(0.0, 0.0))
    m.add_design_variable("d")
    for name, x in (("N0", 0.0), ("N1", 0.5), ("M0", 0.5), ("M1", 1.0)):
        m.add_node(name, x, 0.0)
    m.add_beam("e0", "N0", "N1", STEEL, design="d")
    m.add_beam("e1", "M0", "M1", STEEL, design="d")
    m.pin_ground("N0", "base")
    extra(m)
    return m


def test_robot_constraints_equal_the_hand_written_rows(small):
    """The joint classes give the rows the robot was written with (pin, theta1(t), hinge A, theta2(t))."""
    model = small.model
    s = assemble(model)
    q = np.random.default_rng(1).normal(size=model.n_dof)
    t = 0.137
    i0, ia, ib = model.node_dofs("L1_0"), model.node_dofs("L1_2"), model.node_dofs("L2_0")
    f1, f2 = (c.function for c in model.constraints if isinstance(c, PrescribedRotation))
    want = [q[i0[0]] - 0.0, q[i0[1]] - 0.0, q[i0[2]] - float(ca.evalf(f1(ca.DM(t)))),
            q[ia[0]] - q[ib[0]], q[ia[1]] - q[ib[1]], q[ib[2]] - float(ca.evalf(f2(ca.DM(t))))]
    assert np.asarray(s.phi(q, t)).ravel() == pytest.approx(want, abs=1e-15)
    assert [type(c).__name__ for c in model.constraints] == ["GroundPin", "PrescribedRotation", "Revolute",
                                                             "PrescribedRotation"]


def test_input_errors_name_the_joint_and_value():
    with pytest.raises(InputError, match=r"joint 'hinge\(N1,X\)': unknown node 'X'"):
        assemble(_two_beams(lambda m: m.hinge("N1", "X")))
    with pytest.raises(InputError, match=r"joint 'slide': axis of zero length, got \(0.0, 0.0\)"):
        assemble(_two_beams(lambda m: m.prismatic("M1", axis=(0.0, 0.0), name="slide")))
    with pytest.raises(InputError, match=r"joint 'rotation\(N0\)': prescribed function must return a CasADi "
                                         r"scalar, got"):
        assemble(_two_beams(lambda m: m.prescribe_rotation("N0", lambda t: ca.vertcat(t, t))))
    with pytest.raises(InputError, match=r"joint 'rotation\(N0\)': prescribed function must return a CasADi "
                                         r"scalar, got 'zero'"):
        assemble(_two_beams(lambda m: m.prescribe_rotation("N0", lambda t: "zero")))
    with pytest.raises(InputError, match=r"joint 'base': name used twice"):
        assemble(_two_beams(lambda m: m.pin_ground("M0", "base")))
    with pytest.raises(InputError, match=r"joint: expected one of"):
        _two_beams(lambda m: m.add_joint(("N0", "N1")))


def test_redundant_loop_constraints_are_named():
    # N1 and M0 coincide: pinning both to the ground and hinging them repeats two rows
    def redundant(m):
        m.pin_ground("M0", "pin M0")
        m.hinge("N1", "M0", "hinge N1-M0")
        m.pin_ground("N1", "pin N1")
    with pytest.raises(InputError, match=r"joints \['pin M0', 'hinge N1-M0', 'pin N1'\]: redundant"):
        assemble(_two_beams(redundant))

    # a weld already shares the position: a hinge on the same pair is redundant
    def weld_and_hinge(m):
        m.weld("N1", "M0", "weld")
        m.hinge("N1", "M0", "hinge")
    with pytest.raises(InputError, match=r"joints \['weld', 'hinge'\]: redundant constraints"):
        assemble(_two_beams(weld_and_hinge))
    # the same model with the weld alone is accepted: 5 independent rows
    assert assemble(_two_beams(lambda m: m.weld("N1", "M0"))).n_con == 5


def test_robot_is_not_redundant(small):
    """validate() accepts the robot; independently, Phi_q at the reference has full row rank: the 6 rows
    (ground pin 2, base rotation 1, hinge A 2, link 2's root rotation 1) are independent."""
    assert small.model.validate() is None
    s = assemble(small.model)
    q, t = ca.SX.sym("q", s.n_dof), ca.SX.sym("t")
    jac = ca.Function("phi_q", [q, t], [ca.jacobian(s.phi(q, t), q)])
    sv = np.linalg.svd(np.asarray(jac(s.q_ref, 0.0)), compute_uv=False)
    assert s.n_con == len(sv) == 6
    assert sv.min() > 1e-3 * sv.max()


def test_reduced_coordinates_use_the_linear_flag():
    s = assemble(_two_beams(lambda m: (m.weld("N1", "M0"), m.prismatic("M1", (1.0, 0.0)))))
    rc = reduced_coordinates(s)
    assert rc.n_red == s.n_dof - s.n_con
    s = assemble(_two_beams(lambda m: (m.hinge("N1", "M0"), m.prismatic("M1", (1.0, 0.0), frame="N0",
                                                                        name="slot"))))
    with pytest.raises(InputError, match=r"constraint 'slot': reduced coordinates need constraints linear "
                                         r"in q .*Prismatic is not"):
        reduced_coordinates(s)


def test_pairwise_hinges_at_one_point_are_redundant():
    """Three members meeting at one point hinged pairwise (a closed loop of hinges): one pair too many."""
    m = Model(gravity=(0.0, 0.0))
    m.add_design_variable("d")
    for name, (x, y) in {"A": (0, 0), "P1": (1, 0), "P2": (1, 0), "P3": (1, 0), "E2": (1, 1), "E3": (2, 0)}.items():
        m.add_node(name, x, y)
    for name, a, b in (("m1", "A", "P1"), ("m2", "P2", "E2"), ("m3", "P3", "E3")):
        m.add_beam(name, a, b, STEEL, design="d")
    m.pin_ground("A")
    m.hinge("P1", "P2", "h12")
    m.hinge("P2", "P3", "h23")
    m.hinge("P1", "P3", "h13")
    with pytest.raises(InputError, match=r"joints \['h12', 'h23', 'h13'\]: redundant constraints"):
        m.validate()
