"""The chord stepper's LU (casmbs/dynamics/chord_stepper.py) per factorization: in the unknowns' own order
against reverse Cuthill-McKee, across sizes, to choose ``REORDER_MIN`` (the size from which it reorders).

For each system, its step Jacobian ``ga_step_G_jac_z`` at the reference state (CasADi VM, no kernel
compiled) is factorized by the driver's own ``casmbs_lu`` (its C taken from the driver's source and
compiled with the driver's default flags into a small library with a timing loop): in the order of the
unknowns, with the bandwidths of that order (what the stepper does below ``REORDER_MIN``), and after
reverse Cuthill-McKee (above). Printed per system: unknowns, both bandwidth pairs, CPU microseconds per
factorization (copy into the band storage + LU, the median of ``--repeat`` timings of ``--reps``
factorizations each) and the ratio own / RCM, so the threshold is the size from which the ratio stays
above 1.

    python scripts/bench_band_lu.py                      # planar robot and spatial robot meshes
    python scripts/bench_band_lu.py --repeat 7 --reps 400
"""
from __future__ import annotations

import argparse
import ctypes
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from casmbs import codegen  # noqa: E402
from casmbs.design.problem import load_problem_module  # noqa: E402
from casmbs.dynamics import chord_stepper, genalpha, step_kernels  # noqa: E402
from casmbs.fem.assembly import assemble  # noqa: E402
from casmbs.fem.assembly3d import assemble3d  # noqa: E402

_HARNESS = r"""
#include <math.h>
#include <string.h>
#include <time.h>
typedef double casadi_real;
typedef long long casadi_int;
%s
/* CPU ns per factorization: reps x (copy A0 into the work array, LU) */
double casmbs_bench_lu(casadi_int n, casadi_int bl, casadi_int bu, const casadi_real* A0, casadi_int reps,
                       casadi_real* A, casadi_int* piv) {
  const casadi_int nb = (2 * bl + bu + 1) * n;
  struct timespec t0, t1; casadi_int r; int bad = 0;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
  for (r = 0; r < reps; ++r) { memcpy(A, A0, sizeof(casadi_real) * nb); bad |= casmbs_lu(A, n, bl, bu, piv); }
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
  if (bad) return -1;
  return ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / reps;
}
"""


def lu_source() -> str:
    """The driver's band storage macro and ``casmbs_lu``, from its source."""
    src = chord_stepper._SOURCE
    return src[src.index("#define CB(i, j)"):src.index("static void casmbs_lu_solve")]


def harness():
    """The timing loop compiled with the driver's default flags, loaded by ctypes."""
    folder = Path(tempfile.mkdtemp(prefix="bench_band_lu_"))
    c_file, so = folder / "lu.c", folder / "lu.so"
    c_file.write_text(_HARNESS % lu_source())
    subprocess.run([codegen.compiler(), *codegen.default_flags(), "-fPIC", "-shared", str(c_file), "-o", str(so),
                    "-lm"], check=True)
    fn = ctypes.CDLL(str(so)).casmbs_bench_lu
    i64, dp = ctypes.c_longlong, ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [i64, i64, i64, dp, i64, dp, ctypes.POINTER(ctypes.c_longlong)]
    fn.restype = ctypes.c_double
    return fn


def band_storage(J: np.ndarray, pos: np.ndarray, bl: int, bu: int) -> np.ndarray:
    """J (n, n) permuted symmetrically (unknown i at position pos[i]) in the driver's band storage."""
    n = J.shape[0]
    A = np.zeros((2 * bl + bu + 1) * n)
    r, c = np.nonzero(J)
    i, j = pos[r], pos[c]
    A[(i - j + bl + bu) + j * (2 * bl + bu + 1)] = J[r, c]
    return A


def jacobian(system, design) -> tuple:
    """(J dense at the reference state and ``design``, its CSC colind, row) of the system's ``ga_step_G_jac_z``."""
    n, m = system.n_dof, system.n_con
    _, jac_z, _ = step_kernels.step_kernels(system, genalpha.parameters(0.5))
    z = np.concatenate([system.q_ref, np.zeros(m)])
    beta = system.basis_params if system.n_param else []
    par = np.concatenate([system.q_ref, np.zeros(3 * n), [0.0, 1e-3], design, beta])
    Js = jac_z(z, par)[0]
    sp = Js.sparsity()
    return np.asarray(Js.full()), np.asarray(sp.colind()), np.asarray(sp.row())


def time_lu(fn, J, pos, bl, bu, reps: int, repeat: int) -> float:
    """Median CPU microseconds per factorization."""
    n = J.shape[0]
    A0 = band_storage(J, pos, bl, bu)
    A, piv = np.zeros_like(A0), np.zeros(n, dtype=np.int64)
    dp = ctypes.POINTER(ctypes.c_double)
    runs = []
    for _ in range(repeat):
        ns = fn(n, bl, bu, A0.ctypes.data_as(dp), reps, A.ctypes.data_as(dp),
                piv.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)))
        if ns < 0:
            raise SystemExit("singular Jacobian")
        runs.append(ns / 1e3)
    return statistics.median(runs)


def problem(name: str):
    return load_problem_module(str(ROOT / "problems" / f"{name}.py"))


def systems():
    """(label, system, design) of small shipped problems, the planar robot and the spatial robot at their meshes."""
    for name in ("slider_crank", "four_bar", "spin_up_beam"):
        pb = problem(name).build()
        yield name, assemble(pb.model), pb.design0
    robot, spatial = problem("robot_2dof"), problem("spatial_robot")
    for ns in (1, 2, 4, 8, 16):
        pb = robot.build(n_sub=ns)
        yield f"planar robot n_sub {ns}", assemble(pb.model), pb.design0
    for ns in (1, 2, 4, 8):
        pb = spatial.build(n_sub=ns)
        yield f"spatial robot n_sub {ns}", assemble3d(pb.model), pb.design0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=200, help="factorizations per timing")
    ap.add_argument("--repeat", type=int, default=5, help="timings per system and order (the median is printed)")
    a = ap.parse_args(argv)
    fn = harness()
    print(f"LU per factorization (CPU us, median of {a.repeat} x {a.reps}; flags {' '.join(codegen.default_flags())})")
    print(f"  {'system':<24} {'n + m':>6} {'own (bl, bu)':>13} {'own us':>9} {'RCM (bl, bu)':>13} {'RCM us':>9} "
          f"{'own / RCM':>9}")
    for label, system, design in systems():
        J, colind, row = jacobian(system, np.asarray(design, dtype=float))
        n = J.shape[0]
        own = np.arange(n, dtype=np.int64)
        gap = own[row] - own[np.repeat(np.arange(n), np.diff(colind))]
        own_band = (int(max(gap.max(initial=0), 0)), int(max(-gap.min(initial=0), 0)))
        saved = chord_stepper.REORDER_MIN
        chord_stepper.REORDER_MIN = 0                  # RCM at every size
        try:
            pos, bl, bu = chord_stepper.band_ordering(colind, row, n)
        finally:
            chord_stepper.REORDER_MIN = saved
        t_own = time_lu(fn, J, own, *own_band, a.reps, a.repeat)
        t_rcm = time_lu(fn, J, pos, bl, bu, a.reps, a.repeat)
        print(f"  {label:<24} {n:>6} {str(own_band):>13} {t_own:>9.1f} {str((bl, bu)):>13} {t_rcm:>9.1f} "
              f"{t_own / t_rcm:>9.2f}", flush=True)
    print(f"REORDER_MIN = {chord_stepper.REORDER_MIN} (casmbs/dynamics/chord_stepper.py)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
