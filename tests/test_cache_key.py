"""The compile cache's key (casmbs/codegen.py ``_key``): one serialization stream of all the functions. A changed
function, name, flag or Jacobian request changes the key; the same functions built again give the same key."""
from __future__ import annotations

import casadi as ca

from casmbs import codegen

ARGS = ((), ("-O0",), "cc", "cc 1.0")


def _kernels(factor: float = 2.0, name: str = "g"):
    """An SX element kernel mapped over 3 elements inside two MX functions (they share it, as the step
    kernels share their element kernel), built anew on every call."""
    x = ca.SX.sym("x", 2)
    elem = ca.Function("elem", [x], [ca.vertcat(ca.sin(x[0]) * factor, x[1] ** 2)])
    X = ca.MX.sym("X", 2, 3)
    f = ca.Function("f", [X], [ca.sum2(elem.map(3)(X))])
    g = ca.Function(name, [X], [ca.jacobian(ca.sum2(elem.map(3)(X)), X)])
    return [f, g]


def test_the_same_functions_built_again_give_the_same_key():
    assert codegen._key(_kernels(), *ARGS) == codegen._key(_kernels(), *ARGS)


def test_a_changed_function_changes_the_key():
    """A constant inside the shared element kernel (2 -> 2 + 1e-15 relative), a name, the order of the
    functions, the flags and the Jacobian request each give another key."""
    base = codegen._key(_kernels(), *ARGS)
    keys = {codegen._key(_kernels(2.0 * (1 + 1e-15)), *ARGS), codegen._key(_kernels(name="h"), *ARGS),
            codegen._key(_kernels()[::-1], *ARGS), codegen._key(_kernels(), (), ("-O1",), "cc", "cc 1.0"),
            codegen._key(_kernels(), ("f",), ("-O0",), "cc", "cc 1.0"), codegen._key(_kernels()[:1], *ARGS)}
    assert base not in keys and len(keys) == 6

