"""Exceptions of casmbs. Every message names the offending item and its value."""


class CasmbsError(Exception):
    """Base class of casmbs errors."""


class InputError(CasmbsError, ValueError):
    """Bad user input, detected before any symbolic build."""


class StepConvergenceError(CasmbsError, RuntimeError):
    """A time step (or static solve) whose Newton iterations did not converge."""

    def __init__(self, message: str, t: float | None = None, residual: float | None = None):
        super().__init__(message)
        self.t = t
        self.residual = residual
