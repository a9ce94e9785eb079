"""The bodies of a planar model beyond its beams: floating-frame (FFR) bodies and continuum bodies.

A mixin of :class:`~casmbs.fem.model.Model`, :class:`ModelBodies`: what the model does for its
FFR bodies (their coordinates in q, their fixed or symbolic bases, the expressions of their virtual
nodes) and for its plane-stress continua, kept apart from the nodes, beams and joints of the facade.

Floating-frame bodies (:mod:`casmbs.fem.ffr`: ``add_ffr_body``) add their frame node as a plain node
and their elastic coordinates ``"<body>.q_<node>.<ux|uy|phi>"``, ``"<body>.eta<k>"`` after all nodal
coordinates; their other nodes are *virtual*: joints and loads reach them through
:meth:`ModelBodies.coordinates`, expressions of the frame and the elastic coordinates::

    X_node(q) = node_coordinates(body, Phi, p),   p = (x, y, theta, q_f) of the body

Continuum bodies (:mod:`casmbs.fem.plane_stress`: ``add_continuum_body``) bring point nodes with
translational dofs only, ``"<node>.x"``, ``"<node>.y"``, attached through :mod:`casmbs.fem.interface`.
"""
from __future__ import annotations

import math
import numbers
from contextlib import contextmanager
from dataclasses import replace
from typing import Callable

import casadi as ca

from ..errors import InputError
from .plane_stress import ContinuumBody


class ModelBodies:
    """FFR and continuum bodies of a :class:`~casmbs.fem.model.Model` (see the module docstring)."""

    def add_continuum_body(self, name: str, mesh, E: float, nu: float, rho: float, thickness: float) -> ContinuumBody:
        """A plane-stress body on ``mesh`` (:mod:`casmbs.fem.mesh2d`): ``E`` [Pa], ``nu``, ``rho`` [kg/m^3],
        ``thickness`` [m]. Its point nodes are ``"<name>.n<i>"`` (mesh node i), its elements
        ``"<name>.e<k>"``; attach it with :mod:`casmbs.fem.interface` spiders."""
        if any(c.name == name for c in self.continua):
            raise InputError(f"continuum body {name!r}: defined twice")
        nodes = tuple(f"{name}.n{i}" for i in range(mesh.n_nodes))
        for nd, (x, y) in zip(nodes, mesh.X):
            self.add_point_node(nd, x, y)
        body = ContinuumBody(name, tuple(tuple(nodes[i] for i in el) for el in mesh.elements), float(E),
                             float(nu), float(rho), float(thickness))
        self.continua.append(body)
        return body

    def continuum_body(self, name: str) -> ContinuumBody:
        for c in self.continua:
            if c.name == name:
                return c
        raise InputError(f"continuum body {name!r}: unknown (bodies: {[c.name for c in self.continua]})")

    def set_continuum_design(self, name: str, design) -> None:
        """Let the densities ``design`` (:class:`casmbs.design.topology.DensityDesign`) scale body ``name``."""
        k = self.continua.index(self.continuum_body(name))
        self.continua[k] = replace(self.continua[k], design=design)

    def add_ffr_body(self, body: FFRBody) -> FFRBody:
        """A floating-frame body (:class:`~casmbs.fem.ffr.FFRBody`); its frame node becomes a model node."""
        from .ffr import FFRBody               # lazy: loaded with the first FFR body
        if not isinstance(body, FFRBody):
            raise InputError(f"FFR body: expected an FFRBody, got {body!r}")
        body.validate()
        if any(b.name == body.name for b in self.ffr_bodies):
            raise InputError(f"FFR body {body.name!r}: defined twice")
        taken = set(self.nodes) | set(self.virtual_nodes())
        for n in body.node_names:
            if n in taken:
                raise InputError(f"FFR body {body.name!r}: node {n!r} is already defined")
        frame = next(n for n in body.nodes if n[0] == body.frame_node)
        self.add_node(*frame)
        self.ffr_bodies.append(body)
        return body

    def ffr_dofs(self, body: FFRBody) -> list:
        """Indices in q of ``body``'s coordinates ``p = (x, y, theta, q_f)`` (frame node, then elastic)."""
        start = self._dof_table()[2]
        for b in self.ffr_bodies:
            if b.name == body.name:
                return self.node_dofs(b.frame_node) + list(range(start, start + b.n_elastic))
            start += b.n_elastic
        raise InputError(f"FFR body {body.name!r}: not in this model")

    def ffr_props(self, body: FFRBody, design) -> list:
        """Per element of ``body`` its section properties (EA, EI, c_shear, rhoA, rhoI, A, I, c) at ``design``."""
        return [e.section.evaluate(self.beam_values(e, design)) for e in body.elements]

    def set_ffr_basis(self, design) -> None:
        """Recompute every FFR body's basis at ``design`` (SI, declared order): the bodies' ``basis`` become
        its values (a new fixed basis; functions assembled before keep the old one)."""
        d = self.check_design(design)
        values = dict(zip(self.design_names, (float(x) for x in d)))
        for k, b in enumerate(self.ffr_bodies):
            used = {v for e in b.elements for v in self.beam_parameters(e).values() if isinstance(v, str)}
            self.ffr_bodies[k] = replace(b, basis={v: values[v] for v in sorted(used)})
        self._ffr_bases.clear()

    @contextmanager
    def ffr_full_bases(self):
        """Within the block every FFR body is its full linear FE model: every node an interface node of a
        Craig-Bampton basis without normal modes, so ``Phi`` is the identity on the dofs besides the frame
        node's and the elastic coordinates are the nodal deformations ``u`` (body frame). The bodies, their
        bases and the coordinate layout are restored on exit."""
        bodies, bases = list(self.ffr_bodies), dict(self._ffr_bases)
        self.ffr_bodies[:] = [replace(b, reduction="craig-bampton", modes=0,
                                      interface=(b.frame_node,) + tuple(n for n in b.node_names if n != b.frame_node))
                              for b in bodies]
        self._ffr_bases.clear()
        try:
            yield self
        finally:
            self.ffr_bodies[:] = bodies
            self._ffr_bases.clear()
            self._ffr_bases.update(bases)

    def ffr_basis(self, body: FFRBody):
        """The fixed basis of ``body`` (:func:`casmbs.fem.ffr.reduce` at ``body.basis``), computed once."""
        if body.name not in self._ffr_bases:
            self._check_ffr_basis(body)
            basis = dict(body.basis or {})
            # a variable the body does not use gets a placeholder: its value is never read
            d = [float(basis.get(n, 1.0)) for n in self.design_names]
            from . import ffr
            self._ffr_bases[body.name] = ffr.reduce(body, [{k: float(v) for k, v in p.items()}
                                                           for p in self.ffr_props(body, d)])
        return self._ffr_bases[body.name]

    def _check_ffr_interface(self, joint) -> None:
        """A joint on an FFR body attaches at one of its interface nodes (their dofs are kept by the reduction)."""
        for b in self.ffr_bodies:
            for n in joint.nodes:
                if n in b.node_names and n not in b.interface:
                    raise InputError(f"FFR body {b.name!r}: joint {joint.name!r} attaches at node {n!r}, which is not "
                                     f"one of its interface nodes {list(b.interface)} (the reduction keeps only "
                                     f"theirs); add it to the body's interface")

    def _check_ffr_basis(self, b: FFRBody) -> None:
        for e in b.elements:
            e.section.validate(f"FFR body {b.name!r} element {e.name!r} section")
            self._check_beam_parameters(e)
        used = sorted({v for e in b.elements for v in self.beam_parameters(e).values() if isinstance(v, str)})
        basis = b.basis or {}
        for v in used:
            val = basis.get(v)
            if not (isinstance(val, numbers.Real) and math.isfinite(val) and val > 0):
                raise InputError(f"FFR body {b.name!r}: basis must give design variable {v!r} a value > 0 "
                                 f"(SI; the design at which its modes are computed), got {val!r}")

    @contextmanager
    def ffr_symbolic_bases(self, phis: dict):
        """Within the block :meth:`coordinates` takes ``Phi`` of the named FFR bodies from ``phis`` ({body:
        SX (n_dof_b, n_q)}): expressions built there depend on the bases (design derivatives of outputs
        through a basis that follows the design)."""
        self._ffr_phi = dict(phis)
        try:
            yield self
        finally:
            self._ffr_phi = {}

    def coordinates(self, q) -> Callable:
        """``node -> (x, y, theta)`` for q (CasADi, n_dof): the slice of a node's coordinates, or the
        expression of a virtual node of an FFR body (:func:`casmbs.fem.ffr.node_coordinates`)."""
        virtual = {}
        for b in self.ffr_bodies:
            from . import ffr
            p = ca.vertcat(*[q[i] for i in self.ffr_dofs(b)])
            basis = self._ffr_phi[b.name] if b.name in self._ffr_phi else self.ffr_basis(b)
            for name, X in ffr.node_coordinates(b, basis, p).items():
                if name != b.frame_node:
                    virtual[name] = X
        return lambda n: virtual[n] if n in virtual else tuple(q[i] for i in self.node_dofs(n))
