r"""Ahead-of-time compilation of CasADi functions, cached on disk.

:func:`compile_functions` generates C for a set of ``ca.Function`` (CasADi
``CodeGenerator``), compiles it with the system C compiler into one shared
library and loads every function back with ``ca.external``. :func:`compiled`
does the same for one function.

Derivatives. An external function has exactly the derivatives its library
provides (CasADi looks for ``jac_<name>``, ``fwd<N>_<name>`` and
``adj<N>_<name>`` in the same library). With ``jacobian`` the library also holds
``jac_<name>`` (``f.jacobian()``, exact AD, generated with the function); CasADi
then forms forward and reverse derivatives with *any* number of directions as
products with that Jacobian. Second derivatives are not available from a
compiled function: keep the symbolic function where Hessians are needed.

Cache. The library goes to ``cache_dir``, else ``$CASMBS_CACHE``, else
``~/.cache/casmbs``, named by a SHA-256 key of everything that determines it:
the CasADi version, the compiler (path and ``--version``), the flags, the
jacobian request, the names and the functions' serialized form (their exact
expression graphs, in one CasADi serialization stream, which writes a function
that several call once; CasADi generates the same C from the same graph). A second build of the
same functions loads the library without generating or compiling anything. The
compiler writes to a temporary file that is renamed into place (atomic on
POSIX), so parallel processes never load a half-written library; beside it a
record ``<library>.sha256`` holds its SHA-256 and size, checked before every load:
a library that does not match (truncated, or from before the record) is compiled
again instead of being loaded (a truncated library mapped into the process ends it
with SIGBUS). Temporary files of a compile are removed on any exception; those of
a process that was killed (their names carry host and process id) are removed by
the next compile in the same folder.

Trust. Loading a library runs its code as the calling user, so the cache is only
used when nobody else can write to it (:func:`untrusted`): the folder and every
library must be owned by the user or by root and not writable by group or others
(mode & 0o022 == 0). A new folder is created with mode 0700. A folder that fails
the check is not used: a warning names it and the reason, and the libraries go to
the private per-user cache ``~/.cache/casmbs`` instead (or, if that fails the check
too, a temporary folder of the process). A library that fails the check in a
trusted folder is compiled again over it.

Fallback. Without a compiler (``$CC``, else ``cc`` or ``gcc`` on ``PATH``), or
when compilation fails, a warning is logged and the original functions are
returned: the results are the same, only slower.

Flags. ``-Og`` is the default: on the robot's former expanded step kernels (3.0 MB
of C) it compiled in 60 % of the time of ``-O1`` (``-O2`` is slower still) and ran as
fast; ``-O0`` compiles 4x faster but runs 4x slower (scripts/bench_simulate.py
``--flags-study``; the element-mapped kernels of today are 0.7-0.9 MB for any mesh).
"""
from __future__ import annotations

import functools
import hashlib
import logging
import os
import re
import shlex
import shutil
import socket
import stat
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from .errors import InputError

log = logging.getLogger(__name__)

DEFAULT_FLAGS = ("-Og",)       # $CASMBS_CFLAGS (split like a shell) replaces them when flags=None
COMPILE_TIMEOUT_S = 1800.0     # a compiler run that takes longer is treated as failed
_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


@dataclass
class CompileResult:
    """Outcome of :func:`compile_functions`.

    ``functions``: name -> ``ca.Function`` (external when ``compiled``, else the
    original); ``cache_hit``: loaded from the cache without compiling;
    ``time_s``: wall time of the whole call (key, generation, compiler, loading);
    ``source_bytes``: size of the generated C (None on a cache hit or when not
    generated); ``message``: why it was not compiled, if it was not.
    """

    functions: dict
    compiled: bool
    cache_hit: bool = False
    library: str | None = None
    time_s: float = 0.0
    source_bytes: int | None = None
    message: str = ""
    flags: tuple = field(default_factory=tuple)


def compiler() -> str | None:
    """Path of the C compiler: ``$CC`` if set (None if it is not found), else ``cc`` or ``gcc``."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        found = shutil.which(cc)
        if found is None:
            log.warning("C compiler $CC = %r not found; CasADi functions stay uncompiled", cc)
        return found
    return shutil.which("cc") or shutil.which("gcc")


@functools.lru_cache(maxsize=None)
def _compiler_identity(cc: str) -> str | None:
    """First line of ``cc --version``, None if the compiler does not run."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    lines = (out.stdout or out.stderr).strip().splitlines()
    return lines[0] if lines else cc


def untrusted(path) -> str:
    """Why the cache may not load from ``path`` (a folder or a library), ``""`` if it may.

    Trusted: owned by the calling user or by root, and not writable by group or others.
    """
    st = os.stat(path)
    uid = os.getuid()
    if st.st_uid not in (uid, 0):
        return f"owned by uid {st.st_uid}, not by you (uid {uid}) or root"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        who = " and ".join(w for w, bit in (("group", stat.S_IWGRP), ("others", stat.S_IWOTH)) if st.st_mode & bit)
        return f"writable by {who} (mode {stat.S_IMODE(st.st_mode):o})"
    return ""


def _make_folder(folder: Path) -> str:
    """Create ``folder`` (mode 0700) if missing; why it is not trusted, ``""`` if it is."""
    if not folder.is_dir():
        folder.parent.mkdir(parents=True, exist_ok=True)
        try:
            folder.mkdir(mode=0o700)
        except FileExistsError:       # made by a parallel process meanwhile, or not a folder
            if not folder.is_dir():
                raise NotADirectoryError(f"{folder} exists and is not a folder") from None
    return untrusted(folder)


_process_folder: list = []      # the temporary folder of this process, once made
_warned: set = set()


def _private_folder(rejected: Path) -> Path:
    """``~/.cache/casmbs`` if trusted and not ``rejected``, else a temporary folder (0700) of this process."""
    home = Path.home() / ".cache" / "casmbs"
    try:
        if home.resolve() != rejected.resolve() and not _make_folder(home):
            return home
    except OSError:
        pass
    if not _process_folder:
        _process_folder.append(Path(tempfile.mkdtemp(prefix="casmbs-cache-")))
    return _process_folder[0]


def cache_folder(cache_dir=None) -> Path:
    """The cache folder (created, mode 0700): ``cache_dir``, else ``$CASMBS_CACHE``, else ``~/.cache/casmbs``.

    A folder that others could write to, or that another user owns, is replaced by a
    private one with a warning (module docstring, "Trust").
    """
    folder = cache_dir or os.environ.get("CASMBS_CACHE") or Path.home() / ".cache" / "casmbs"
    folder = Path(folder).expanduser()
    why = _make_folder(folder)
    if not why:
        return folder
    private = _private_folder(folder)
    if str(folder) not in _warned:
        _warned.add(str(folder))
        log.warning("compile cache %s is not used: %s; a library there could have been planted by someone else "
                    "and would run as you. Compiling into the private cache %s instead (make the folder yours "
                    "and not group- or world-writable, e.g. chmod go-w, or use a per-user CASMBS_CACHE)",
                    folder, why, private)
    return private


def env_compile_option(name: str = "CASMBS_COMPILE") -> bool | None:
    """The environment's compile setting: True, False, or None (unset: automatic)."""
    raw = os.environ.get(name, "").strip().lower()
    if raw == "":
        return None
    if raw in _TRUE:
        return True
    if raw in _FALSE:
        return False
    raise InputError(f"environment variable {name}: must be one of {_TRUE + _FALSE} or empty, got {raw!r}")


def default_flags() -> tuple:
    """``$CASMBS_CFLAGS`` split like a shell command line, else :data:`DEFAULT_FLAGS`."""
    raw = os.environ.get("CASMBS_CFLAGS", "").strip()
    return tuple(shlex.split(raw)) if raw else DEFAULT_FLAGS


def _key(functions, jacobian: tuple, flags: tuple, cc: str, cc_id: str, extra_source: str = "") -> str:
    h = hashlib.sha256()
    parts = (ca.__version__, cc, cc_id, repr(tuple(flags)), repr(tuple(jacobian)))
    for part in parts + ((extra_source,) if extra_source else ()):   # keys without it unchanged
        h.update(part.encode())
        h.update(b"\0")
    for f in functions:   # custom Jacobians are among the functions here
        h.update(f.name().encode())
        h.update(b"\0")
    # one stream for all: a function the others call (an element kernel's map) is written once, not per caller
    # (the robot's three step kernels: 2.5 MB of text instead of 3.6 MB, 30 % less CPU than f.serialize() each)
    stream = ca.StringSerializer()
    stream.pack(list(functions))
    h.update(stream.encode().encode())
    return h.hexdigest()[:24]


def _load(functions, path: Path) -> dict:
    return {f.name(): ca.external(f.name(), str(path)) for f in functions}


RECORD_SUFFIX = ".sha256"     # beside each library: "<sha256 hex> <size in bytes>"
STALE_TEMP_S = 2 * COMPILE_TIMEOUT_S   # a temporary file older than this belongs to no running compile


def _record_text(path: Path) -> str:
    data = Path(path).read_bytes()
    return f"{hashlib.sha256(data).hexdigest()} {len(data)}\n"


def _record_path(path: Path) -> Path:
    return path.with_name(path.name + RECORD_SUFFIX)


def _mismatch(path: Path) -> str:
    """Why the library at ``path`` may not be loaded (untrusted, no record, size or checksum), ``""`` if it may."""
    why = untrusted(path)
    if why:
        return why
    try:
        digest, size = _record_path(path).read_text().split()
    except (OSError, ValueError):
        return "no valid checksum record beside it"
    if os.path.getsize(path) != int(size):
        return f"size {os.path.getsize(path)} bytes, the record says {size}"
    if _record_text(path).split()[0] != digest:
        return "its SHA-256 differs from the record"
    return ""


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "-", socket.gethostname())


def _temp_prefix(stem: str) -> str:
    return f".{stem}.{_host()}.{os.getpid()}."


def _remove_stale_temps(folder: Path, stem: str) -> None:
    """Remove the temporary files of compiles that died: this host's dead processes, or older than STALE_TEMP_S."""
    host, now = _host(), time.time()
    for tmp in folder.glob(f".{stem}.*"):
        parts = tmp.name[len(stem) + 2:].split(".")
        if len(parts) < 3 or not (tmp.name.endswith(".c") or tmp.name.endswith(".so.tmp")):
            continue
        try:
            dead = parts[0] == host and parts[1].isdigit() and not _alive(int(parts[1]))
            if dead or now - tmp.stat().st_mtime > STALE_TEMP_S:
                tmp.unlink()
                log.info("removed %s, left by a compile that did not finish", tmp)
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _fallback(functions, t0: float, message: str, level=logging.WARNING, **kw) -> CompileResult:
    log.log(level, "%s; using the uncompiled CasADi functions", message)
    return CompileResult({f.name(): f for f in functions}, False, time_s=time.perf_counter() - t0,
                         message=message, **kw)


def compile_functions(functions, *, jacobian=(), cache_dir=None, flags=None,
                      max_source_bytes: int | None = None, build: bool = True,
                      extra_source: str = "") -> CompileResult:
    """Compile ``functions`` (a list of ``ca.Function``) into one cached shared library.

    ``jacobian``: names of the functions whose Jacobian (``jac_<name>``) goes
    into the library, which gives them exact first derivatives (any number of
    forward or reverse directions); or a dict {name: Jacobian function} to supply
    it (named ``jac_<name>``, the signature of ``f.jacobian()``: inputs, then
    the outputs with empty sparsity; outputs ``jac_<out>_<in>``), e.g. one
    assembled more cheaply than CasADi's AD of ``f``. ``max_source_bytes``: on a cache miss, do not
    compile C larger than this (fallback instead). ``build=False``: load from the
    cache only, never compile. ``flags``: compiler flags, default
    :func:`default_flags`. ``extra_source``: C appended to the generated code (it
    may call the functions by name; part of the cache key), e.g. the compiled time
    loop of :mod:`casmbs.dynamics.chord_stepper`, reached through ``ctypes`` at
    ``CompileResult.library``. See the module docstring for the cache and the fallback.
    """
    t0 = time.perf_counter()
    functions = list(functions)
    flags = default_flags() if flags is None else tuple(flags)
    names, custom, jacobian = _checked_jacobians(functions, jacobian)
    cc = compiler()
    cc_id = _compiler_identity(cc) if cc else None
    if cc is None or cc_id is None:
        return _fallback(functions, t0, "no working C compiler ($CC, cc, gcc)", flags=flags)

    try:
        key = _key(functions + list(custom.values()), jacobian, flags, cc, cc_id, extra_source)
    except RuntimeError as exc:   # e.g. a function that holds a Python callback
        return _fallback(functions, t0, f"cannot serialize {names} for the cache key ({exc})", flags=flags)
    stem = re.sub(r"[^A-Za-z0-9_]", "_", names[0])[:40]
    try:
        folder = cache_folder(cache_dir)
    except OSError as exc:
        return _fallback(functions, t0, f"compile cache folder not usable ({exc})", flags=flags)
    path = folder / f"{stem}_{key}.so"
    hit = _cached(functions, path, t0, flags)
    if hit is not None:
        return hit
    if not build:
        return _fallback(functions, t0, f"{stem}: not in the compile cache", logging.INFO, flags=flags)

    try:
        source = _generate(functions, jacobian, custom, f"casmbs_{stem}_{key}") + extra_source
    except RuntimeError as exc:   # e.g. a plugin without code generation (rootfinder 'newton')
        return _fallback(functions, t0, f"{stem}: code generation failed ({exc})", flags=flags)
    size = len(source)
    if max_source_bytes is not None and size > max_source_bytes:
        return _fallback(functions, t0, f"{stem}: generated C is {size / 1e6:.1f} MB, above the "
                         f"{max_source_bytes / 1e6:.1f} MB limit for automatic compilation", logging.INFO,
                         source_bytes=size, flags=flags)
    failure = _build_library(cc, flags, source, folder, stem, path)
    if failure:
        return _fallback(functions, t0, failure, source_bytes=size, flags=flags)
    loaded = _load(functions, path)
    dt = time.perf_counter() - t0
    log.info("compiled %s in %.1f s -> %s", stem, dt, path)
    return CompileResult(loaded, True, False, str(path), dt, size, flags=flags)


def _checked_jacobians(functions, jacobian) -> tuple:
    """(names, custom Jacobians {name: function}, names with a Jacobian) of :func:`compile_functions`'
    arguments, checked: unique names, Jacobians of known functions, custom ones named ``jac_<name>``."""
    names = [f.name() for f in functions]
    if len(set(names)) != len(names):
        raise InputError(f"functions: names must be unique, got {names}")
    unknown = set(jacobian) - set(names)
    if unknown:
        raise InputError(f"jacobian: {sorted(unknown)} are not among the functions {names}")
    custom = dict(jacobian) if isinstance(jacobian, dict) else {}
    for name, jf in custom.items():
        if not isinstance(jf, ca.Function) or jf.name() != f"jac_{name}":
            raise InputError(f"jacobian[{name!r}]: must be a ca.Function named 'jac_{name}', got {jf!r}")
    return names, custom, tuple(jacobian)


def _cached(functions, path: Path, t0: float, flags: tuple) -> CompileResult | None:
    """The library at ``path`` loaded, if it is there, matches its checksum record and loads; else None
    (and the reason logged: it is compiled again)."""
    if not path.exists():
        return None
    why = _mismatch(path)
    if why:   # no record: a library of an earlier casmbs, or a parallel compile renaming it just now
        log.log(logging.INFO if why.startswith("no valid checksum") else logging.WARNING,
                "cached library %s is not loaded: %s; compiling it again", path, why)
        return None
    try:
        loaded = _load(functions, path)
        return CompileResult(loaded, True, True, str(path), time.perf_counter() - t0, flags=flags)
    except RuntimeError as exc:  # unreadable library: compile it again below
        log.warning("cached library %s does not load (%s); compiling it again", path, exc)
        return None


def _generate(functions, jacobian: tuple, custom: dict, name: str) -> str:
    """The C of ``functions`` and of the Jacobians asked for (custom ones as given); RuntimeError when
    CasADi cannot generate code for one."""
    cg = ca.CodeGenerator(name, {"with_header": False})
    for f in functions:
        cg.add(f)
        if f.name() in jacobian:
            cg.add(custom[f.name()] if f.name() in custom else f.jacobian())
    return cg.dump()


def run_compiler(cmd: list, timeout: float) -> subprocess.CompletedProcess:
    """``cmd`` in a process group of its own, its output captured; on a timeout (``TimeoutExpired``) or an
    interrupt the whole group is killed: ``cc`` alone would leave its ``cc1`` running (an orphan that kept
    2.4 GB and a core after a 1800 s timeout on 54 MB of C)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException:
        try:
            os.killpg(proc.pid, 9)
        except ProcessLookupError:
            pass
        proc.communicate()
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _build_library(cc: str, flags: tuple, source: str, folder: Path, stem: str, path: Path) -> str:
    """Compile ``source`` and move the library and its checksum record to ``path`` atomically (temporary
    files in ``folder``, removed whatever happens); '' on success, else why it failed."""
    c_file = so_tmp = record_tmp = ""
    try:
        _remove_stale_temps(folder, stem)
        prefix = _temp_prefix(stem)
        fd, c_file = tempfile.mkstemp(prefix=prefix, suffix=".c", dir=folder)
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        so_fd, so_tmp = tempfile.mkstemp(prefix=prefix, suffix=".so.tmp", dir=folder)
        os.close(so_fd)
        cmd = [cc, *flags, "-fPIC", "-shared", c_file, "-o", so_tmp, "-lm"]
        log.info("compiling %s (%.1f MB of C): %s", stem, len(source) / 1e6, " ".join(cmd))
        try:
            out = run_compiler(cmd, COMPILE_TIMEOUT_S)
        except (OSError, subprocess.SubprocessError) as exc:
            return f"{stem}: compiler {cc} failed to run ({exc})"
        if out.returncode != 0:
            tail = "\n".join(out.stderr.strip().splitlines()[-5:])
            return f"{stem}: compilation failed (exit {out.returncode}): {tail}"
        os.chmod(so_tmp, 0o755)     # never group- or world-writable, whatever the umask
        with open(so_tmp, "rb") as fh:
            os.fsync(fh.fileno())
        record_fd, record_tmp = tempfile.mkstemp(prefix=prefix, suffix=".so.tmp", dir=folder)
        with os.fdopen(record_fd, "w") as fh:
            fh.write(_record_text(Path(so_tmp)))
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(record_tmp, 0o644)
        os.replace(so_tmp, path)    # atomic: a parallel process sees the old file or the whole new one
        os.replace(record_tmp, _record_path(path))
    except OSError as exc:
        return f"{stem}: cannot write to the compile cache {folder} ({exc})"
    finally:
        for tmp in (c_file, so_tmp, record_tmp):
            if tmp and os.path.exists(tmp):
                os.remove(tmp)
    return ""


def compiled(function: ca.Function, cache_dir=None, flags=None, jacobian: bool = True) -> ca.Function:
    """``function`` compiled to C and loaded as an external (cached; the original on fallback).

    With ``jacobian`` (default) the library also holds the exact Jacobian, so
    the result has first derivatives in any number of directions.
    """
    res = compile_functions([function], jacobian=[function.name()] if jacobian else [],
                            cache_dir=cache_dir, flags=flags)
    return res.functions[function.name()]
