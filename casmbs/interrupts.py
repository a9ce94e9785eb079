"""Ctrl-C (SIGINT) and a batch scheduler's stop (SIGTERM) that survive CasADi.

Measured with CasADi 3.8.2: CasADi polls Python's signals while its functions and
solvers run; with Python's default handler the ``KeyboardInterrupt`` raised there
becomes a C++ ``KeyboardInterruptException`` that Ipopt swallows (the solver returns
``NonIpopt_Exception_Thrown`` with outputs not to be trusted), and a CasADi function
evaluated outside a solver raises ``RuntimeError``. Worse, when that happens inside
CasADi's evaluation of Python code, the interpreter marks the KeyboardInterrupt as
unhandled and ends the process with SIGINT (exit status -2) whatever the program
returns.

So :func:`catch_interrupts` installs, for the duration of a job, a handler of SIGINT
and SIGTERM that only remembers the request (a second signal raises KeyboardInterrupt
at once: the user's hard stop); the job acts on it at its check points with
:func:`raise_if_requested`, always from Python code: every recorded iteration
(``Hooks.record``), every simulation of the nested method, every EQSL pass, and
between the solve job's steps. Inside :func:`shielded` (the writing of an interrupted
job's result) every signal is only remembered, so a second Ctrl-C 20 ms after the
first cannot cut the result file short.

Outside a job, :func:`terminate_like_interrupt` (installed by the CLI) makes SIGTERM
raise KeyboardInterrupt as SIGINT does by default. :func:`last_signal` tells which of
the two stopped the run; the CLI exits with ``128 + signal`` (130 for SIGINT, 143 for
SIGTERM).
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)

_state = {"requested": None, "shielded": False, "again": False, "last": None}


def requested() -> bool:
    """True if SIGINT or SIGTERM arrived inside the current :func:`catch_interrupts` block (False outside any)."""
    return _state["requested"] is not None


def raise_if_requested() -> None:
    """Raise KeyboardInterrupt if SIGINT or SIGTERM arrived since the block began."""
    if _state["requested"] is not None:
        raise KeyboardInterrupt


def requested_again() -> bool:
    """True if a second signal arrived (while :func:`shielded`) after the first of the current block."""
    return _state["again"]


def last_signal() -> int | None:
    """The signal number of the last SIGINT or SIGTERM seen by a handler of this module (None: none)."""
    return _state["last"]


def signal_name(signum: int | None = None) -> str:
    """``SIGINT`` or ``SIGTERM`` of ``signum`` (default: :func:`last_signal`, SIGINT if none)."""
    signum = _state["last"] if signum is None else signum
    return signal.Signals(signum or signal.SIGINT).name


def exit_status() -> int:
    """The shell's status of a run stopped by :func:`last_signal`: 128 + its number (130 if none)."""
    return 128 + int(_state["last"] or signal.SIGINT)


def _handler(signum, frame):
    _state["last"] = signum
    if _state["requested"] is None:
        _state["requested"] = signum
        return
    _state["again"] = True
    if not _state["shielded"]:
        raise KeyboardInterrupt       # the second signal: stop now


def _raise(signum, frame):
    _state["last"] = signum
    raise KeyboardInterrupt


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def terminate_like_interrupt():
    """In the block SIGTERM raises KeyboardInterrupt (main thread only), as SIGINT does by default;
    :func:`last_signal` starts at None."""
    _state["last"] = None
    previous = signal.signal(signal.SIGTERM, _raise) if _main_thread() else None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


@contextmanager
def catch_interrupts():
    """Remember SIGINT and SIGTERM during the block (main thread only; elsewhere a no-op besides the reset)."""
    _state.update(requested=None, shielded=False, again=False)
    main = _main_thread()
    previous = {s: signal.signal(s, _handler) for s in SIGNALS} if main else {}
    try:
        yield
    finally:
        _state.update(requested=None, shielded=False, again=False)   # handled inside the block; later code starts clean
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def shielded():
    """Inside :func:`catch_interrupts`: every signal in the block is only remembered (no KeyboardInterrupt)."""
    before = _state["shielded"]
    _state["shielded"] = True
    try:
        yield
    finally:
        _state["shielded"] = before


@contextmanager
def hard_stop():
    """Inside :func:`shielded`: a signal in the block raises KeyboardInterrupt again (an expensive step
    the user may cut short, such as the re-simulation of an interrupted job's design)."""
    before = _state["shielded"]
    _state["shielded"] = False
    try:
        yield
    finally:
        _state["shielded"] = before
