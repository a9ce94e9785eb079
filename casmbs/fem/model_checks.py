"""Validation of a planar model: every item checked, the first bad one named, before any build.

A mixin of :class:`~casmbs.fem.model.Model`, :class:`ModelChecks`: :meth:`ModelChecks.validate` and
its per-kind passes (nodes, gravity, beams and their section parameters, point masses, joints and
their FFR interface nodes, continuum point nodes, loads, rigid bodies, the objective). Redundant
constraints are refused by the rank of ``Phi_q`` at the reference configuration
(:func:`casmbs.fem.joints.redundant_rows`), naming their joints.
"""
from __future__ import annotations

import math

import casadi as ca

from ..errors import InputError
from . import loads as _loads
from .joints import constraint_rows, redundant_rows


class ModelChecks:
    """:meth:`validate` of a :class:`~casmbs.fem.model.Model` (see the module docstring)."""

    # -- validation -------------------------------------------------------
    def validate(self) -> None:
        """Check every item; raise InputError naming the first bad one."""
        for n in self.nodes.values():
            for comp in ("x", "y", "theta"):
                val = getattr(n, comp)
                if not math.isfinite(val):
                    raise InputError(f"node {n.name!r}: {comp} must be finite, got {val!r}")
        if len(self.gravity) != 2 or not all(math.isfinite(g) for g in self.gravity):
            raise InputError(f"gravity: must be 2 finite numbers (m/s^2), got {self.gravity!r}")
        self._validate_ffr_bodies()
        names = set()
        for b in self.beams:
            if b.name in names:
                raise InputError(f"beam {b.name!r}: name used twice")
            names.add(b.name)
            for nd in (b.node1, b.node2):
                if nd not in self.nodes:
                    raise InputError(f"beam {b.name!r}: unknown node {nd!r}")
            n1, n2 = self.nodes[b.node1], self.nodes[b.node2]
            if math.hypot(n2.x - n1.x, n2.y - n1.y) <= 0:
                raise InputError(f"beam {b.name!r}: zero length between {b.node1!r} and {b.node2!r}")
            b.section.validate(f"beam {b.name!r} section")
            self._check_beam_parameters(b)
        for pm in self.masses:
            if pm.node not in self.nodes:
                raise InputError(f"point mass {pm.name!r}: unknown node {pm.node!r}")
            if not pm.mass >= 0 or not pm.inertia >= 0:
                raise InputError(f"point mass {pm.name!r}: mass and inertia must be >= 0, got {pm.mass!r}, {pm.inertia!r}")
        names = set()
        joint_nodes = self.joint_nodes()
        for c in self.constraints:
            if c.name in names:
                raise InputError(f"joint {c.name!r}: name used twice")
            names.add(c.name)
            c.validate(joint_nodes)
            self._check_ffr_interface(c)
        self._check_point_nodes()
        self._check_redundancy()
        self._validate_loads_and_bodies()
        self._check_objective()
        if not (self.beams or self.masses or self.rigid_bodies or self.ffr_bodies or self.continua):
            raise InputError("model: has no beams, no point masses, no rigid bodies, no FFR bodies and no "
                             "continuum bodies")

    def _validate_ffr_bodies(self) -> None:
        """Each FFR body valid, its elements' sections and design variables known, its basis complete;
        beams, point masses and rigid bodies only on plain nodes (an FFR body's masses are its own)."""
        virtual = self.virtual_nodes()
        for b in self.ffr_bodies:
            b.validate()
            self._check_ffr_basis(b)
        for kind, items, attr in (("beam", self.beams, ("node1", "node2")), ("point mass", self.masses, ("node",)),
                                  ("rigid body", self.rigid_bodies, ("node",))):
            for it in items:
                for a in attr:
                    if getattr(it, a) in virtual:
                        raise InputError(f"{kind} {it.name!r}: node {getattr(it, a)!r} is a virtual node of an FFR "
                                         f"body; join it with a joint, or give its mass in the body's masses")

    def _check_point_nodes(self) -> None:
        """Continuum bodies valid and attached; point nodes only in continua and in joints that accept them."""
        point = {n for n, node in self.nodes.items() if node.point}
        names = set()
        for c in self.continua:
            if c.name in names:
                raise InputError(f"continuum body {c.name!r}: name used twice")
            names.add(c.name)
            c.validate(self.nodes, self.design_variables)
        if not point:
            return
        users = [(f"beam {b.name!r}", (b.node1, b.node2)) for b in self.beams]
        users += [(f"point mass {m.name!r}", (m.node,)) for m in self.masses]
        users += [(f"rigid body {r.name!r}", (r.node,)) for r in self.rigid_bodies]
        users += [(f"load {ld.name!r}", tuple(ld.nodes)) for ld in self.loads]
        users += [(f"joint {j.name!r}", j.nodes) for j in self.constraints
                  if not getattr(j, "accepts_point_nodes", False)]
        for what, nodes in users:
            for nd in nodes:
                if nd in point:
                    raise InputError(f"{what}: node {nd!r} is a continuum (point) node with x, y only; attach "
                                     f"the body through a spider (casmbs.fem.interface)")
        attached = {nd for j in self.constraints for nd in j.nodes}
        for c in self.continua:
            if not attached.intersection(c.nodes):
                raise InputError(f"continuum body {c.name!r}: attached to nothing (no joint or spider uses any "
                                 f"of its nodes); add a spider (casmbs.fem.interface) to a node of the mechanism")

    def _validate_loads_and_bodies(self) -> None:
        names = set()
        for ld in self.loads:
            if not isinstance(ld, _loads.LOAD_KINDS):
                raise InputError(f"load {ld!r}: not one of {[k.__name__ for k in _loads.LOAD_KINDS]}")
            if ld.name in names:
                raise InputError(f"load {ld.name!r}: name used twice")
            names.add(ld.name)
            ld.validate(self.joint_nodes())
        names = set()
        for rb in self.rigid_bodies:
            if rb.name in names:
                raise InputError(f"rigid body {rb.name!r}: name used twice")
            names.add(rb.name)
            rb.validate(self.nodes)

    def _check_redundancy(self) -> None:
        """InputError naming the joints whose rows of Phi_q at (q_ref, t = 0) are dependent."""
        import numpy as np

        if not self.constraints:
            return
        q, t = ca.SX.sym("q", self.n_dof), ca.SX.sym("t")
        rows = constraint_rows(self.bound_constraints(), self.coordinates(q), t)
        jac = ca.Function("phi_q_ref", [q, t], [ca.jacobian(ca.vertcat(*rows), q)])
        names = redundant_rows(np.asarray(jac(self.reference_coordinates(), 0.0)), self.constraints)
        if names:
            raise InputError(f"joints {names}: redundant constraints (their rows of Phi_q at the reference "
                             f"configuration are linearly dependent); remove or replace one of them")
