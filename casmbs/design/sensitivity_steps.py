r"""The forward sensitivity recursion's step kernels, shared by :mod:`casmbs.design.sensitivities` (the
direct recursion) and :mod:`casmbs.design.adjoint` (its transpose, and the aggregated forward functional).

One step of the direct recursion (the equations are in :mod:`casmbs.design.sensitivities`): in full
coordinates ``R_z S^z_{n+1} = -(R_x S_n + R_d)`` followed by the linear Newmark update, or in reduced
coordinates ``rho_y S^y_{n+1} = -(rho_x S^y_n + rho_d)``. Each as an expanded SX kernel (fastest per step,
its code grows with the mesh) or an element-mapped MX kernel (code independent of the mesh);
:func:`choose` picks one by the SX kernel's estimated size, :func:`compiled` compiles it like the
simulator's step kernels.
"""
from __future__ import annotations

import inspect
import logging

import casadi as ca
import numpy as np

from .. import codegen
from ..dynamics import genalpha
from ..dynamics.step_kernels import sensitivity_partials
from ..errors import InputError

log = logging.getLogger(__name__)

COMPILE_MIN_STEPS = 500        # compile the sensitivity kernel (if the simulator is compiled) from this many steps
# an expanded SX sensitivity kernel above this many instructions (the robot: 63k at n_sub = 1, 1.5 MB
# of C; 139k at n_sub = 2, 3.2 MB; 307k at n_sub = 4, 7.1 MB) gives way to the element-mapped MX kernel,
# whose C does not grow with the mesh (0.4 MB)
SX_KERNEL_MAX_INSTRUCTIONS = 150_000


def compiled(sim, kernel: ca.Function) -> ca.Function:
    """``kernel`` compiled like the simulator's step kernels (disk cache), or as it is.

    Like the simulator, short runs only load a library already in the cache, and under the automatic
    choice a library above the simulator's size limit is not compiled (``Simulator.derivative_source_limit``:
    a spatial simulation compiles by default, its derivative kernels only with ``compile=True``).
    """
    if not getattr(sim, "compiled", False):
        return kernel
    res = codegen.compile_functions([kernel], build=len(sim.t) - 1 >= COMPILE_MIN_STEPS,
                                    max_source_bytes=getattr(sim, "derivative_source_limit", None))
    log.info("%s: %s (%.1f s)", kernel.name(), "compiled" if res.compiled else res.message, res.time_s)
    return res.functions[kernel.name()]


def estimated_sx_instructions(sim, sx_builder, *args) -> int:
    """The SX kernel's instruction count at ``n_design`` directions, from two probes at 1 and 2.

    The kernel is one factorization of the step Jacobian plus, per direction (design variable),
    a directional derivative of the residual, a back substitution and the Newmark update: affine
    in the number of directions. The probes build the same kernel with only the first one or two
    directions (a fraction of the full build's time: the robot's 40-variable kernel, 1.39 M
    instructions, took 23 s to build before it was discarded for the MX kernel).
    """
    nd = sim.system.n_design
    if nd <= 2 or "n_dir" not in inspect.signature(sx_builder).parameters:   # no probe: build it
        return sx_builder(sim, *args).n_instructions()
    i1, i2 = (sx_builder(sim, *args, n_dir=k).n_instructions() for k in (1, 2))
    return i1 + (nd - 1) * (i2 - i1)


def choose(sim, sx_builder, mx_builder, *args, max_instructions: int | None = None) -> ca.Function:
    """The expanded SX kernel while it is small (fastest per step), else the element-mapped MX kernel
    (code independent of the mesh; 1.6x the SX kernel's time per step on the robot's default mesh).

    The size is first estimated (:func:`estimated_sx_instructions`), so a large SX kernel is never
    built; near the threshold (within 20 %) the kernel is built and counted exactly. A builder without
    the probe argument ``n_dir`` (the adjoint's) is built and counted, as before. ``max_instructions``:
    the threshold, default :data:`SX_KERNEL_MAX_INSTRUCTIONS` read at the call (the forward recursion
    passes :data:`casmbs.design.sensitivities.SX_KERNEL_MAX_INSTRUCTIONS`, the knob it has always had).
    """
    limit = SX_KERNEL_MAX_INSTRUCTIONS if max_instructions is None else max_instructions
    est = estimated_sx_instructions(sim, sx_builder, *args)
    kernel = None
    if est <= 1.2 * limit:
        kernel = sx_builder(sim, *args)
        est = kernel.n_instructions()
    if est > limit:
        log.info("%s: about %d SX instructions, above %d: element-mapped kernel instead",
                 sx_builder.__name__, est, limit)
        kernel = mx_builder(sim, *args)
    return compiled(sim, kernel)


def sensitivity_step(sim, max_instructions: int | None = None) -> ca.Function:
    """``ga_sens_kernel(S0, x0, x1, t1, h, d) -> S1`` (:func:`sensitivity_step_sx` or
    :func:`sensitivity_step_mx`, by :func:`choose`)."""
    return choose(sim, sensitivity_step_sx, sensitivity_step_mx, max_instructions=max_instructions)


def reduced_sensitivity_step(sim, rc, max_instructions: int | None = None) -> ca.Function:
    """``ga_sens_reduced(S0, x1, t1, h, d) -> S1`` (:func:`reduced_sensitivity_step_sx` or ``_mx``, by
    :func:`choose`)."""
    return choose(sim, reduced_sensitivity_step_sx, reduced_sensitivity_step_mx, rc, max_instructions=max_instructions)


def sensitivity_step_sx(sim, n_dir: int | None = None) -> ca.Function:
    """``ga_sens_kernel(S0, x0, x1, t1, h, d) -> S1``: one step of the direct recursion, full coordinates.

    ``x1`` is the converged packed state of the step from ``x0`` (its ``(q, mu)`` the
    root ``z1``); ``S0``, ``S1`` are (layout.size, n_design) state sensitivities. The whole
    step is one SX kernel: the Jacobian, a symbolic dense solve of the small (n + m)
    system and the linear Newmark update, so one compiled call per step. Its code
    grows with the mesh (:data:`SX_KERNEL_MAX_INSTRUCTIONS`).
    """
    L, p, s = sim.layout, sim.params, sim.system
    n, m, nd = s.n_dof, s.n_con, s.n_design
    x0, x1 = ca.SX.sym("x0", L.size), ca.SX.sym("x1", L.size)
    k = nd if n_dir is None else n_dir     # directions: the first k design variables (a size probe)
    S0, d = ca.SX.sym("S0", L.size, k), ca.SX.sym("d", nd)
    t1, h = ca.SX.sym("t1"), ca.SX.sym("h")
    z = ca.SX.sym("z1", n + m)
    X0, sl = L.unpack(x0), L.slices()
    R = sim.residual(z[:n], z[n:], X0["q"], X0["v"], X0["acc"], X0["a"], t1, h, d)
    w, W = ca.vertcat(x0, d), ca.vertcat(S0, ca.DM.eye(nd)[:, :k])
    v1, acc1, a1 = genalpha.newmark_update(p, z[:n], X0["q"], X0["v"], X0["acc"], X0["a"], h)
    R_d = ca.jtimes(R, w, W) + ca.vertcat(p.beta * h**2 * basis_term(sim, z[:n], v1, acc1, t1, d, k), ca.SX(m, k))
    Sz = -ca.solve(ca.jacobian(R, z), R_d)
    xz = L.pack(z[:n], v1, acc1, a1, z[n:])
    S1 = ca.substitute(ca.jtimes(xz, z, Sz) + ca.jtimes(xz, w, W), z, ca.vertcat(x1[sl["q"]], x1[sl["mu"]]))
    kernel = ca.Function("ga_sens_kernel", [S0, x0, x1, t1, h, d], [S1], ["S0", "x0", "x1", "t1", "h", "d"], ["S1"])
    return kernel


def sensitivity_step_mx(sim) -> ca.Function:
    """``ga_sens_kernel(S0, x0, x1, t1, h, d) -> S1``: one step of the direct recursion, full coordinates.

    ``x1`` is the converged packed state of the step from ``x0`` (its ``(q, mu)`` the
    root ``z1``); ``S0``, ``S1`` are (layout.size, n_design) state sensitivities. One MX
    kernel: the step residual's Jacobians ``R_z``, ``R_par`` assembled from the element
    kernels (``sim.step_jacobian``, :mod:`casmbs.dynamics.step_kernels`, so its code does
    not grow with the mesh), a sparse solve of the (n + m) system and the linear
    Newmark update; one compiled call per step.
    """
    L, p, s = sim.layout, sim.params, sim.system
    n, m, nd = s.n_dof, s.n_con, s.n_design
    x0, x1 = ca.MX.sym("x0", L.size), ca.MX.sym("x1", L.size)
    S0, d = ca.MX.sym("S0", L.size, nd), ca.MX.sym("d", nd)
    t1, h = ca.MX.sym("t1"), ca.MX.sym("h")
    X0, X1 = L.unpack(x0), L.unpack(x1)
    z1 = ca.vertcat(X1["q"], X1["mu"])
    R_z, R_par = sim.step_jacobian(z1, ca.vertcat(X0["q"], X0["v"], X0["acc"], X0["a"], t1, h,
                                                  sim.kernel_design(d)), 0)
    # par = (x0[:4n], t1, h, d, kappa): dR/d(x0, d) (S0; I) = R_par[:, :4n] S0[:4n] + R_par[:, 4n+2:] dkappa_total/dd
    Sz = -ca.solve(R_z, R_par[:, :4 * n] @ S0[:4 * n, :] + R_par[:, 4 * n + 2:] @ sim.design_map(d))
    # the Newmark update is linear: x1 = X_z z1 + X_w w, w = (x0, d), with X_z, X_w depending on h only
    zs, ws, hs = ca.MX.sym("z", n + m), ca.MX.sym("w", L.size + nd), ca.MX.sym("h")
    W0 = L.unpack(ws[:L.size])
    v1, acc1, a1 = genalpha.newmark_update(p, zs[:n], W0["q"], W0["v"], W0["acc"], W0["a"], hs)
    xz = L.pack(zs[:n], v1, acc1, a1, zs[n:])
    lin = ca.Function("ga_newmark_jac", [zs, ws, hs], [ca.jacobian(xz, zs), ca.jacobian(xz, ws)])
    X_z, X_w = lin(z1, ca.vertcat(x0, d), h)
    S1 = X_z @ Sz + X_w @ ca.vertcat(S0, ca.DM.eye(nd))
    return ca.Function("ga_sens_kernel", [S0, x0, x1, t1, h, d], [S1], ["S0", "x0", "x1", "t1", "h", "d"], ["S1"])



def basis_term(sim, q, v, acc, t, d, k: int):
    r"""``(dr/dbeta) B[:, :k]`` (n, k), SX: the residual's change through the FFR bases when they follow the
    design, ``B = sim.basis_jacobian`` (:func:`casmbs.fem.assembly.ffr_parameter_jacobian`); zero for the fixed
    basis (``B`` None) or without FFR bodies. Only the FFR forces depend on ``beta`` (the joints at
    Craig-Bampton interface nodes do not)."""
    s = sim.system
    B = getattr(sim, "basis_jacobian", None)
    if B is None or not s.n_param:
        return ca.SX(s.n_dof, k)
    beta = ca.SX.sym("beta", s.n_param)
    term = ca.jtimes(s.residual_rest_p(q, v, acc, t, d, beta), beta, ca.DM(np.asarray(B)[:, :k]))
    return ca.substitute(term, beta, ca.DM(s.basis_params))


def reduced_sensitivity_step_sx(sim, rc, n_dir: int | None = None) -> ca.Function:
    """``ga_sens_reduced(S0, x1, t1, h, d) -> S1``: the direct recursion in reduced coordinates, one
    expanded SX graph (the fastest per step; its code grows with the mesh).

    ``S0``, ``S1``: (4 r, n_design) sensitivities of ``(y, w, y_acc, y_a)``, the
    independent coordinates of ``(q, v, acc, a)`` (:mod:`casmbs.dynamics.reduced`); ``x1`` the
    converged packed state of the step's end. Linearized about it, with deviations
    ``dy1`` and ``dx0 = (dy0, dw0, dy_acc0, dy_a0)`` (the Newmark update is linear and
    homogeneous, so the deviations obey it alone)::

        rho = beta h^2 N^T r(q1 + N dy1, v1 + N dw1, acc1 + N dy_acc1, t1, d),
        (dw1, dy_acc1, dy_a1) = newmark_update(dy1, dx0, h)
        rho_y S^y_1 = -(rho_x0 S_0 + rho_d)      (r x r, no multipliers)
    """
    L, p, s = sim.layout, sim.params, sim.system
    r, nd = rc.n_red, s.n_design
    N = ca.DM(rc.N)
    k = nd if n_dir is None else n_dir     # directions: the first k design variables (a size probe)
    x1, d = ca.SX.sym("x1", L.size), ca.SX.sym("d", nd)
    S0, t1, h = ca.SX.sym("S0", 4 * r, k), ca.SX.sym("t1"), ca.SX.sym("h")
    dy1, dx0 = ca.SX.sym("dy1", r), ca.SX.sym("dx0", 4 * r)
    y0, w0, ya0, a0 = ca.vertsplit(dx0, [0, r, 2 * r, 3 * r, 4 * r])
    w1, ya1, a1 = genalpha.newmark_update(p, dy1, y0, w0, ya0, a0, h)
    X1 = L.unpack(x1)
    rho = p.beta * h**2 * (N.T @ s.residual(X1["q"] + N @ dy1, X1["v"] + N @ w1, X1["acc"] + N @ ya1, t1, d))
    rhs = ca.jtimes(rho, ca.vertcat(dx0, d), ca.vertcat(S0, ca.DM.eye(nd)[:, :k]))
    rhs = rhs + p.beta * h**2 * (N.T @ basis_term(sim, X1["q"], X1["v"], X1["acc"], t1, d, k))
    Sy = -ca.solve(ca.jacobian(rho, dy1), rhs)
    dev = ca.vertcat(dy1, dx0)
    S1 = ca.vertcat(Sy, *[ca.jtimes(e, dev, ca.vertcat(Sy, S0)) for e in (w1, ya1, a1)])
    S1 = ca.substitute(S1, dev, ca.SX.zeros(dev.numel()))
    kernel = ca.Function("ga_sens_reduced", [S0, x1, t1, h, d], [S1], ["S0", "x1", "t1", "h", "d"], ["S1"])
    return kernel


def newmark_coefficients(p) -> ca.Function:
    """``h -> c`` (3, 5): ``(v1, acc1, a1)`` of Eqs. (4)-(6) as ``c (q1, q0, v0, acc0, a0)``, componentwise."""
    x, h = ca.SX.sym("x", 5), ca.SX.sym("h")
    return ca.Function("ga_newmark_coefficients", [h], [ca.jacobian(ca.vertcat(*genalpha.newmark_update(p, *ca.vertsplit(x), h)), x)])


def reduced_sensitivity_step_mx(sim, rc) -> ca.Function:
    """``ga_sens_reduced(S0, x1, t1, h, d) -> S1``: the recursion of :func:`reduced_sensitivity_step_sx`
    (same arguments and equations), with the Newmark update written componentwise,
    ``(dw1, dy_acc1, dy_a1) = c (dy1, dx0)`` (c (3, 5)), and the partials spelled out::

        rho_y = beta h^2 N^T (r_q + c_10 r_v + c_20 r_acc) N
        rho_x0 S_0 + rho_d = beta h^2 N^T (r_v N W_0 + r_acc N A_0 + r_d),  W_0 = sum_k c_1k S0_k, ...

    with ``r_q, r_v, r_acc, r_d`` the residual's sparse partials, assembled from the element kernels
    (:func:`casmbs.dynamics.step_kernels.sensitivity_partials`): MX, code independent of the mesh.
    """
    if getattr(sim, "basis_jacobian", None) is not None and sim.system.n_param:
        raise InputError("reduced_sensitivity_step_mx: the FFR basis following the design (Simulator.basis_jacobian) "
                         "is carried by the SX kernels and the full-coordinate MX kernel only")
    L, p, s = sim.layout, sim.params, sim.system
    r, nd = rc.n_red, s.n_design
    N = rc.N_sparse      # sparse (a dense DM would make every product below dense)
    x1, d = ca.MX.sym("x1", L.size), ca.MX.sym("d", nd)
    S0, t1, h = ca.MX.sym("S0", 4 * r, nd), ca.MX.sym("t1"), ca.MX.sym("h")
    X1 = L.unpack(x1)
    # the Newmark update acts componentwise: (w1, ya1, a1) = c (dy1, dy0, dw0, dy_acc0, dy_a0), c (3, 5) of h
    c = newmark_coefficients(p)(h)
    blocks = ca.vertsplit(S0, [0, r, 2 * r, 3 * r, 4 * r])           # S0 of y, w, y_acc, y_a
    dev0 = [sum(c[i, k + 1] * blocks[k] for k in range(4)) for i in range(3)]   # x0 part of (w1, ya1, a1)
    A, b = sensitivity_partials(s)(X1["q"], X1["v"], X1["acc"], t1, d, c[0, 0], c[1, 0], N @ dev0[0], N @ dev0[1])
    bh2 = p.beta * h**2
    rho_y = bh2 * (N.T @ (A @ N))
    rhs = bh2 * (N.T @ b)
    Sy = -ca.solve(rho_y, rhs)
    S1 = ca.vertcat(Sy, *[c[i, 0] * Sy + dev0[i] for i in range(3)])
    return ca.Function("ga_sens_reduced", [S0, x1, t1, h, d], [S1], ["S0", "x1", "t1", "h", "d"], ["S1"])

