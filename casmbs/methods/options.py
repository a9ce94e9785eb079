"""Reading ``--solver-option name=value`` strings, shared by the methods.

Numbers are parsed; every other text stays a string (so Ipopt's ``yes``/``no``
options pass through unchanged). Booleans are read only for options a method
declares boolean, with :func:`parse_bool`. :func:`check_ipopt_options` checks the options
meant for Ipopt on a one-variable NLP before the real build.
"""
from __future__ import annotations

import re

from ..errors import InputError

_BOOL = {"1": True, "true": True, "yes": True, "on": True, "0": False, "false": False, "no": False, "off": False}


def parse_number(text):
    """int or float for numeric text, the text itself otherwise; non-strings unchanged."""
    if not isinstance(text, str):
        return text
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_bool(name: str, text) -> bool:
    """A boolean option; raises InputError naming the option and the value."""
    if isinstance(text, bool):
        return text
    key = str(text).strip().lower()
    if key not in _BOOL:
        raise InputError(f"solver option {name!r}: expected true or false, got {text!r}")
    return _BOOL[key]


#: CasADi's type assertions of an option value, as words
_EXPECTED = {"int": "an integer", "double": "a number", "string": "a word", "bool": "true or false"}


def _ipopt_refusal(options: dict) -> str | None:
    """Why Ipopt refuses ``options`` on a one-variable NLP (built and solved in milliseconds), None if it does not."""
    import casadi as ca

    from ..quiet import c_stdout_captured

    x = ca.SX.sym("x")
    ipopt = dict({"print_level": 0, "sb": "yes"}, **options)
    with c_stdout_captured() as printed:
        try:
            solver = ca.nlpsol("ipopt_option_check", "ipopt", {"x": x, "f": (x - 1) ** 2},
                               {"ipopt": ipopt, "print_time": False, "error_on_fail": False})
            solver(x0=0.0)
            status = solver.stats().get("return_status")
            reason = None if status != "Invalid_Option" else "Ipopt reports Invalid_Option"
        except RuntimeError as exc:
            reason = str(exc)
    if reason is None:
        return None
    said = [ln.strip() for ln in "".join(printed).splitlines() if ln.strip() and not ln.startswith("#")]
    m = re.search(r'Assertion "is_(\w+)\(\)" failed', reason)
    if m:
        return f"expected {_EXPECTED.get(m.group(1), m.group(1))}"
    m = re.search(r"No such IPOPT option: (\S+)", reason)
    if m:
        return "no such Ipopt option"
    last = reason.strip().splitlines()[-1].split(": ", 1)[-1] if reason.strip() else reason
    return "; ".join(([said[0]] if said else []) + [last])


def check_ipopt_options(options: dict) -> None:
    """Every option Ipopt is to receive checked by name, type and value before the real (slow) build;
    InputError ``solver option 'NAME': Ipopt refuses VALUE: <why>``."""
    if _ipopt_refusal(options) is None:
        return
    for name, value in options.items():
        why = _ipopt_refusal({name: value})
        if why == "no such Ipopt option":
            raise InputError(f"solver option {name!r}: unknown (neither the method's nor Ipopt's)")
        if why is not None:
            raise InputError(f"solver option {name!r}: Ipopt refuses {value!r}: {why}")
    raise InputError(f"solver options {sorted(options)}: Ipopt refuses them together: {_ipopt_refusal(options)}")
