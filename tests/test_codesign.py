"""Free drives (casmbs.methods.free_drives): the robot's structure and motion optimized together, on a short
rest-to-rest sweep (T = 0.2 s, amplitude 0.08 m: the peak accelerations of Eq. 21 at T = 0.5 s, held to 0.26 s)."""
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history, simulator_for
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.methods import free_drives as fdm
from casmbs.methods import simultaneous
from casmbs.methods.simultaneous import IPOPT_DEFAULTS, build_solver, split_options
from casmbs.methods.transcription import BLOCKS, TranscriptionOptions, transcribe
from casmbs.report.solve_job import Hooks, run_solve_job

robot = load_problem_module(str(Path(__file__).resolve().parents[1] / "problems" / "robot_2dof.py"))

TINY = dict(robot.SMALL, h=4e-3, hold_after_T=True, T=0.2, amplitude=0.08, eq22_t_end=0.26, rigid_reference="nodal")
DRIVES = ("theta1(t)", "link-2 absolute angle(t)")
IPOPT = {**IPOPT_DEFAULTS, "max_iter": 100, "tol": 1e-10}


@pytest.fixture(scope="module")
def tiny():
    pb = robot.build(**TINY)
    system = assemble(pb.model)
    reference = simulator_for(pb, "eq22", system).run(np.full(4, 0.04))
    return pb, system, reference


def _solve(tr, fix_drives=False):
    lbx, ubx = tr.lbx.copy(), tr.ubx.copy()
    if fix_drives:
        cols = np.hstack([tr.layout.free_index(b) for b in BLOCKS]).ravel()
        lbx[cols] = ubx[cols] = 0.0
    sol = build_solver(tr, IPOPT)(x0=tr.x0, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)
    return np.asarray(sol["x"]).ravel(), np.asarray(sol["g"]).ravel()


def test_nodal_rigid_reference_equals_prescribed(tiny):
    """rigid_reference=nodal (drive nodes' angles in q) equals the prescribed functions of t to round-off."""
    pb, system, reference = tiny
    pa = robot.build(**{**TINY, "rigid_reference": "prescribed"})
    for f in ("eq22", "eq23"):
        a, b = measure_history(pa, f, reference), measure_history(pb, f, reference)
        assert a.max() > 1e-4 and np.abs(a - b).max() < 1e-14
    ya = np.asarray(pa.output_function().map(len(reference.t))(reference.q.T, reference.t[None, :]))
    yb = np.asarray(pb.output_function().map(len(reference.t))(reference.q.T, reference.t[None, :]))
    assert np.abs(ya - yb).max() < 1e-14


def test_free_rows_at_fixed_drives_equal_the_fixed_nlp(tiny):
    """The free-drive NLP at delta = 0 has the fixed NLP's rows and Jacobian, and with the drives fixed by
    bounds it reaches the fixed-motion optimum. The two Ipopt runs take different paths (10 and 24
    iterations: the fixed drive variables leave empty drive_newmark rows, which Ipopt regularizes) and
    stop 1.3e-7 apart in relative mass (3e-6 mm in the diameters), both on the limit to 5e-9 mm."""
    pb, system, reference = tiny
    opts = TranscriptionOptions(jit="no")
    t0 = transcribe(pb, "eq22", reference, system, opts)
    t1 = transcribe(pb, "eq22", reference, system, TranscriptionOptions(jit="no", free_drives=DRIVES, free_until=0.2))
    n0 = t0.x0.size
    assert t1.x0.size > n0 and np.array_equal(t1.x0[:n0], t0.x0)
    rng = np.random.default_rng(1)
    w0 = t0.x0 + 0.1 * rng.normal(size=n0)
    w1 = np.concatenate([w0, np.zeros(t1.x0.size - n0)])
    g0, J0 = (np.asarray(ca.densify(x)) for x in t0.jac_g(w0, []))
    g1, J1 = (np.asarray(ca.densify(x)) for x in t1.jac_g(w1, []))
    m0 = g0.size
    assert np.abs(g1[:m0] - g0).max() < 1e-12 and np.abs(g1[m0:]).max() == 0.0
    assert np.abs(J1[:m0, :n0] - J0).max() < 1e-9 * max(1.0, np.abs(J0).max())
    x0, _g0 = _solve(t0)
    x1, _g1 = _solve(t1, fix_drives=True)
    m_fixed, m_free = (float(system.objective(t.layout.design(x))) for t, x in ((t0, x0), (t1, x1)))
    assert abs(m_free - m_fixed) < 1e-6 * m_fixed
    assert np.abs(t1.layout.design(x1) - t0.layout.design(x0)).max() < 1e-7      # m
    assert abs(t1.measure_mm(_g1).max() - t0.measure_mm(_g0).max()) < 1e-8


def test_codesign_resimulated(tiny):
    """The co-designed optimum (the method's result) re-simulated by the ordinary careful simulator with the
    optimized drives (free_drives.resimulation_problem, as casmbs solve does): the drive data of the steps,
    their discrete rates, the trajectory and the deflection maximum agree with the NLP's."""
    pb, system, reference = tiny
    opt = {"transcription.free_drives": ",".join(DRIVES), "transcription.free_until": "0.2",
           "transcription.free_acc_factor": "1", "transcription.jit": "no"}
    res = simultaneous.solve(pb, "eq22", pb.design0, opt, Hooks())
    assert res.success
    t = res.arrays["t"]
    drives = np.column_stack([res.arrays[k] for k in res.extra["free_drives"]["arrays"]])
    fixed = np.column_stack([np.asarray(ca.Function("b", [s := ca.SX.sym("s")], [j.function(s)]).map(len(t))(t)).ravel()
                             for j in pb.model.constraints if j.name in DRIVES])
    delta = drives - fixed
    free = (t > 0) & (t < 0.2 - 1e-9)
    assert np.abs(delta).max() > 1e-3 and np.all(delta[~free] == 0.0)     # rest to rest: t_0 and from T on
    check = fdm.resimulation_problem(pb, res)
    s2 = assemble(check.model)
    traj = Simulator(s2, t, pb.rho_inf, pb.start, compile=False).run(res.design, careful=True)
    theta = [s2.model.node_dofs(n)[2] for n in ("L1_0", "L2_0")]
    assert np.abs(traj.q[:, theta] - drives).max() < 1e-14
    # the same discrete recursion of the drive data: the NLP's rates satisfy their Newmark rows to its
    # equality violation plus Ipopt's bound relaxation (1e-8, clipped by the method where the acceleration
    # bound is active: measured 2.5e-6 rad/s^2), in units of the drive scales s_f / h^j (s_f = 1e-2 rad)
    viol = res.extra["nlp_equality_violation"] + 1e-8
    for j, b in enumerate(("v", "acc")):
        X = getattr(traj, b)
        assert np.abs(X[:, theta] - res.arrays[b][:, theta]).max() < 10 * viol * 1e-2 / pb.h ** (j + 1)
    assert np.abs(traj.q - res.arrays["q"]).max() < 1e-9
    idx = np.rint(np.asarray(pb.formulation("eq22").instants) / pb.h).astype(int)
    sim_mm = 1e3 * measure_history(check, "eq22", traj)[idx]
    assert abs(sim_mm.max() - res.extra["nlp_max_constraint_mm"]) < 1e-6
    assert abs(sim_mm.max() - 1.0) < 1e-6                   # on its limit


def test_free_drives_refused_where_they_cannot_go(tiny, tmp_path):
    pb, system, reference = tiny
    opt = {"transcription.free_drives": ",".join(DRIVES)}
    with pytest.raises(InputError, match="transcription.free_drives.*only --method simultaneous"):
        run_solve_job(pb, "eq22", "nested", pb.design0, opt, tmp_path)
    with pytest.raises(InputError, match="transcription.free_drives.*fatrop"):
        split_options({**opt, "solver": "fatrop"})
    topts, _, _ = split_options(opt)
    assert topts.free_drives == DRIVES
    with pytest.raises(InputError, match="'hinge A' is a Revolute, not a prescribed rotation"):
        transcribe(pb, "eq22", reference, system, TranscriptionOptions(jit="no", free_drives=("hinge A",)))
    with pytest.raises(InputError, match="depends on t.*rigid_reference=nodal"):
        pa = robot.build(**{**TINY, "rigid_reference": "prescribed"})
        transcribe(pa, "eq22", reference, system, TranscriptionOptions(jit="no", free_drives=DRIVES))
    with pytest.raises(InputError, match="'foo' is no joint of that name"):     # before any simulation
        simultaneous.solve(pb, "eq22", pb.design0, {**opt, "transcription.free_drives": "theta1(t),foo"}, None)
    with pytest.raises(InputError, match="free_until"):
        transcribe(pb, "eq22", reference, system, TranscriptionOptions(jit="no", free_drives=DRIVES, free_until=1.0))
