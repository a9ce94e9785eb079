"""C-level standard output of the solver libraries, kept off the user's terminal.

qpOASES prints its copyright banner whenever a solver is constructed, whatever its
``printLevel``; Ipopt prints why it refuses an option value. Both write to file
descriptor 1 from C/C++, past ``sys.stdout`` (qpOASES) or through it (CasADi routes its
own and Ipopt's messages to Python's ``sys.stdout``), so :func:`c_stdout_captured` points
descriptor 1 at a temporary file and ``sys.stdout`` at a buffer for the block (flushing
the C buffers at both ends) and hands back what was written to either.
"""
from __future__ import annotations

import ctypes
import io
import os
import sys
import tempfile
from contextlib import contextmanager, redirect_stdout


def _flush_c() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):      # no C library to flush: nothing buffered there
        pass


@contextmanager
def c_stdout_captured():
    """Capture what is written to file descriptor 1 and to ``sys.stdout`` during the block; yields a list
    that receives the text at the end of the block."""
    text: list = []
    try:
        sys.stdout.flush()
    except (AttributeError, ValueError):   # a closed or replaced stream
        pass
    _flush_c()
    saved = os.dup(1)
    python_side = io.StringIO()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        try:
            with redirect_stdout(python_side):
                yield text
        finally:
            _flush_c()
            os.dup2(saved, 1)
            os.close(saved)
            sink.seek(0)
            text.append(python_side.getvalue() + sink.read().decode(errors="replace"))
