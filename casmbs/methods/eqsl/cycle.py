r"""The Equivalent Static Load method (paper section 7.3; Choi & Park, CMAME 191, 2002).

The cycle (steps 1-6 of the paper)::

    1. x_0 = design0, it = 0
    2. simulate the multibody system at x_it                  (one dynamic simulation)
    3. ESLs g_eq,it^b(t_n) = K_t^b(x_it, t_ref) u^b_it(t_n)    (Eq. 15, :mod:`casmbs.methods.eqsl.per_body`)
    4. if it > 0 and Eq. (19) < epsilon: stop, the result is x_it
    5. x_it+1 = solution of the static multi-load-case problem (Eq. 20) under g_eq,it
    6. it = it + 1, go to 2

Feasible end (option ``feasible_end``, default ``on``; ``off`` is the paper's plain
cycle): when the design that passes step 4 re-simulates above ``limit (1 +
feasibility_tol)`` (default 1e-3, the solve job's tolerance), the cycle goes on with a
tightened static limit, one static problem and one simulation per cycle, until a
simulated design meets the limit (:class:`FeasibleEnd`). Its passes carry ``phase:
feasible_end`` in the history, the result ``extra["feasibility_phase"]`` (rule, cycles,
simulations, static limits, maxima, outcome, trigger). It follows the Eq. (19) stop and
``max_cycles`` alike (``trigger``); after ``max_cycles`` the result stays ``max_cycles``
(success false: no fixed point), with the feasible design the feasible end reached.
With the feasible end on, a period-2 oscillation of the cycle (a design back within 1e-3 of the one
two passes before, :mod:`casmbs.methods.eqsl.oscillation`) stops it: the lightest simulated design
within the limit is the result (status ``oscillation``, ``extra["oscillation"]``), or with none the
feasible end takes over (trigger ``oscillation``).

Static fallback (option ``static_fallback``, default ``on``): a static problem that fails
(Ipopt at its iteration limit, typically because under the ESLs of a start far from the
optimum no design within the bounds meets the static limit) is solved again by MMA on the
reduced problem (:mod:`casmbs.methods.eqsl.static_adjoint`); when that too misses the limit,
its last iterate, the least excess MMA's elastic subproblem found, is the next design, and
the next pass simulates it under fresh ESLs. History entries carry ``static_fallback``, the
result ``extra["static_fallbacks"]``; ``off`` stops the cycle there (the former behaviour).
Its recovery (part of ``static_fallback=on``): the third design after a least-excess fallback
is replaced by the Aitken extrapolation of the two plain steps since (the least-excess design is
typically the upper bounds, from where the plain cycle contracts by about 1/2 per cycle;
:mod:`casmbs.methods.eqsl.recovery`), ``extra["fallback_recovery"]``.

No feasible design found (part of ``static_fallback=on``): when the static problems of 3 passes in a
row end at their least excess while each pass's simulated design violates the limit, or the least
excess is the violating design just simulated, the cycle stops with status ``no_feasible_design_found``
(success false), the least infeasible simulated design returned, ``extra["no_feasible_design_found"]``
(:mod:`casmbs.methods.eqsl.no_feasible`).

Certificate (option ``polish=on``, default off): the nested method from the EQSL design,
the mass gap to the KKT point it reaches, in ``extra["certificate"]``; ``--method
eqsl+nested`` returns that point (:mod:`casmbs.methods.eqsl.certificate`).

Counting: ``iterations`` = cycles = static problems solved (a cycle is steps 2 to 6;
the last pass stops in step 4), ``dynamic_simulations`` = cycles + 1 when the
test of Eq. (19) (or the feasible end) stops the run, ``inner_iterations`` = Ipopt
iterations summed over the static problems; the polish's simulations are the certificate's.

Static problem (Eq. 20), one NLP for all load cases, built once and solved each
cycle with new parameters. Variables: the design in mm and the static responses
``z^b_n`` in mm and mrad (every body, every constraint instant). Load cases enter
through one ``esl_case`` function mapped over the instants (``ca.Function.map``)::

    minimize    m(x)                                                            (kg)
    s.t.        (K(x) z_n 1e-3 - g_n) / s = 0       s = 1e-3 diag K(x_it)  (row scaling to mm)
                sum_k y_k(z_n, a0_n)^2 <= c_bar^2   y by Eq. (24), mm; squared for smoothness at 0
                x_lo <= x <= x_up

Driver (option ``static_driver``): ``ipopt`` solves the NLP above with its exact Hessian;
``mma`` eliminates the responses (one sparse LU of the equilibrium per evaluation) and takes
the constraints' gradients by the adjoint, ``K^T lambda = dc/dz``, ``dc/dx - lambda^T dR/dx``
(per body one LU of the shared stiffness for all cases, :mod:`~casmbs.methods.eqsl.static_shared`; system:
one per case, :mod:`~casmbs.methods.eqsl.static_cases`); ``auto`` (default) is Ipopt up to the nested method's
100 design variables, MMA above. ``extra["static_nlp"]`` says which and why, and the aggregation.

Frames (option ``eqsl_frame``): ``body`` is the paper's per-body variant above;
``system`` derives the ESLs of the whole mechanism with its drives frozen at each
instant and constrains the formulation's own measure on the static response, with
no Eq. (24) (:mod:`casmbs.methods.eqsl.system_level`, static problem in
:mod:`casmbs.methods.eqsl.system_static`); ``auto`` (default) takes ``body`` where the
problem's Eq. (24) chain is exact and ``system`` otherwise (:func:`select_frame`).
The result's ``extra["eqsl_frame"]`` and ``extra["eqsl_frame_reason"]`` say which and why.

The EQSL fixed point is not claimed to be an optimum of the dynamic problem (the
proof of Park & Kang, JOTA 118, 2003, was refuted by Stolpe, SMO 50, 2014); the
result carries a KKT check of the true dynamic problem instead
(:mod:`casmbs.design.optimality`, option ``kkt``).
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ...design.formulation import resolve
from . import per_body as esl
from . import system_level as esl_system
from .certificate import certificate_text, check_polish, polish
from .feasible_end import FeasibleEnd
from .no_feasible import NoFeasible
from .oscillation import OSCILLATION_RULE, lightest_feasible, period_two
from .recovery import Recovery
from .static_adjoint import choose_driver, measure_nodes
from .static_problems import StaticProblem, StaticSolution  # noqa: F401  (StaticSolution: re-exported)
from ...fem.assembly import assemble
from ...errors import InputError, StepConvergenceError
from ...interrupts import raise_if_requested
from ...design.responses import constraint_values, simulator_for
from ...results import OptimizationResult

log = logging.getLogger(__name__)

MM = 1e-3  # m per NLP unit of the design and of the static responses (mm, mrad)

from .cycle_frames import MAPPING_EXACT_TOL, BodyCycle, SystemCycle, check_frame_options, select_frame  # noqa: F401
from .cycle_text import active_bounds, aggregation_label, where_stopped
from .cycle_options import (DECLARED, DECLARED_POLISHED, DEFAULTS, FRAMES, KKT_SKIPPED, ON_OFF,  # noqa: F401
                            OPTIONS, parse_options)


HISTORY_KEYS = ("iteration", "mass_kg", "max_constraint_mm", "eq19", "inner_iterations", "design_mm",
                "design_si", "dynamic_simulations", "phase", "static_limit_mm")
NO_PROGRESS = " (no progress)"   # the end of a refused fallback's note whose least excess is the design simulated
FALLBACK_MMA_ITER = 100     # MMA iterations of the static fallback at most (each: one LU, one adjoint solve)


def solve(problem, formulation, design0, options: dict, hooks) -> OptimizationResult:
    """Run the EQSL cycle on ``formulation`` from ``design0`` (m): steps 1-6 of the module docstring, then
    the KKT check and the certificate (options ``kkt`` and ``polish``)."""
    opts = parse_options(options)
    check_frame_options(opts)
    formulation = resolve(problem, formulation)     # a name: resolved here once, then passed down
    run = _CycleRun(problem, formulation, opts, hooks)
    d = run.prepare(design0)
    d = run.iterate(d)
    result = run.result(d)
    if opts["polish"] == "on":
        hooks.progress(f"eqsl/{formulation}: certificate, a nested polish from the EQSL design ...")
        cert, _, _ = polish(problem, formulation.name, result, opts["polish_options"], hooks)
        result.extra["certificate"] = cert
        hooks.progress(f"eqsl/{formulation}: {certificate_text(cert)}")
    return result


class _CycleRun:
    """The state of one EQSL run: the frame's cycle, the static problem, the feasible end, the counters.

    :meth:`prepare` checks the start and builds (steps 1-2 of pass 0), :meth:`iterate` runs the passes
    (each: :meth:`_simulate`, :meth:`_record`, :meth:`_verdict` (step 4 or the feasible end),
    :meth:`_static_step` (step 5)), :meth:`result` the record of the returned design.
    """

    def __init__(self, problem, formulation: str, opts: dict, hooks):
        self.problem, self.formulation, self.opts, self.hooks = problem, formulation, opts, hooks
        self.t_start = time.perf_counter()
        self.form = resolve(problem, formulation)
        self.cycles, self.eq19s, self.g_prev, self.d_prev = [], [], None, None
        self.feas = FeasibleEnd(self.form.limit, opts)
        self.recovery = Recovery(opts["static_fallback"] == "on", problem.lower, problem.upper)
        self.no_feasible = NoFeasible()
        self.fixed_point_msg = ""
        self.n_sims = self.n_static = self.inner = 0
        self.status, self.success, self.message = "", False, ""
        self.returned, self.oscillation = None, None    # the pass whose design is the result (None: the last)
        self.last_failed = self.extra_failed = None
        self.fallbacks = []
        self.sim_cpu = 0.0      # CPU s of the last dynamic simulation (process time: the machine may be shared)

    def prepare(self, design0) -> np.ndarray:
        """The checked start design; the system, simulator, instants, frame and static problem built."""
        problem, formulation, opts = self.problem, self.formulation, self.opts
        d = problem.check_start_design(design0)
        ffr = getattr(problem.model, "ffr_bodies", ())
        if ffr:     # the rigid reference and the stiffness of the ESLs here are the beams' (an FFR body has neither)
            raise InputError(f"eqsl: problem {problem.name!r} has floating-frame bodies ({ffr[0].name!r}, ...), which "
                             f"the system and per-body ESLs do not model; use --method eqsl-ffr")
        for name, v, lo, hi in zip(problem.design_names, d, problem.lower, problem.upper):
            if not lo <= v <= hi:
                raise InputError(f"design {name!r}: start value {v!r} m outside its bounds [{lo!r}, {hi!r}] m")
        if opts["polish"] == "on":          # a polish the nested method cannot run fails before any simulation
            check_polish(problem, formulation.name, opts["polish_options"])
        self.system = assemble(problem.model)
        if self.form.uses_design:           # a stress the sections cannot recover fails before any simulation
            esl_system.check_design_measure(problem, self.system, formulation, d)
        self.sim = simulator_for(problem, formulation, self.system)
        self.idx = self.form.indices_on(self.sim.t)
        self.static_driver, self.static_driver_choice = choose_driver(
            opts["static_driver"], len(d), measure_nodes(problem, self.form, len(self.idx)))
        self.cyc = None
        if opts["eqsl_frame"] != "auto":     # bad bodies, mapping or mechanism fail before any simulation
            self._choose_frame(opts["eqsl_frame"], None)
        raise_if_requested()
        cpu = time.process_time()
        self.traj0 = self.sim.run(d)   # the start design's simulation: pass 0 of the cycle, and the frame test
        self.sim_cpu = time.process_time() - cpu
        if self.cyc is None:
            self._choose_frame("auto", self.traj0)
        self.static = self.cyc.static
        self.hooks.progress(f"eqsl/{formulation}: frame {self.frame} ({self.reason}); {self.cyc.describe()}, "
                            f"{len(self.idx)} load cases; static NLP {self.static.n_variables} variables, "
                            f"{self.static.n_equalities} equalities, by {self.static_driver} "
                            f"({self.static_driver_choice})")
        return d

    def _choose_frame(self, requested: str, traj) -> None:
        problem, formulation = self.problem, self.formulation
        self.frame, self.reason, body_model = select_frame(problem, formulation, requested, self.system, traj,
                                                           self.idx)
        driver = self.static_driver
        self.cyc = (BodyCycle(problem, formulation, body_model, len(self.idx), self.opts, driver)
                    if self.frame == "body" else
                    SystemCycle(problem, formulation, self.system, self.sim.t, len(self.idx), self.opts, driver))

    def iterate(self, d) -> np.ndarray:
        """Passes until a stop (step 4, the feasible end, ``max_cycles``) or a failure: the returned design."""
        while True:
            it = len(self.cycles)
            raise_if_requested()        # Ctrl-C: at the latest before the next simulation
            traj = self._simulate(it, d)
            if traj is None:
                return self.d_prev
            rec, cases = self._record(it, traj, d)
            limit_k = self._verdict(rec)
            sol = None if self.status else self._static_step(rec, cases, limit_k, it)
            if sol is not None and self._no_feasible_stop(rec, sol):
                sol = None
            d_next = None if sol is None or not sol.success else self._next_design(rec, sol)
            self.cycles.append(rec)
            self.hooks.record({k: rec[k] for k in HISTORY_KEYS})
            self._progress(rec, d)
            if d_next is None:
                return d if self.returned is None else np.asarray(self.cycles[self.returned]["design_si"])
            self.g_prev, self.d_prev = cases.g, d
            d = d_next

    def _no_feasible_stop(self, rec: dict, sol) -> bool:
        """The stop of :mod:`casmbs.methods.eqsl.no_feasible`: True (status ``no_feasible_design_found``, the least
        infeasible simulated pass returned) after its passes in a row without a feasible static design, or at a
        refused fallback whose least excess is the violating design just simulated."""
        feasible = self.feas.feasible(rec["max_constraint_mm"] * MM)
        stuck = not sol.success and str(rec.get("static_fallback", "")).endswith(NO_PROGRESS) and not feasible
        if stuck:
            self.no_feasible.after_static(rec, True, feasible)
        elif not (sol.success and self.no_feasible.after_static(rec, sol.status == "fallback_least_excess",
                                                                 feasible, rec.get("static_limit_mm"))):
            return False
        before = f"; {self.message}" if stuck else ""
        self.returned = NoFeasible.least_infeasible(self.cycles + [rec])
        self.status, self.success = "no_feasible_design_found", False
        self.message = self.no_feasible.message(bool(self.form.uses_design)) + before
        self.hooks.progress(f"eqsl/{self.formulation}: {self.message}")
        return True

    def _next_design(self, rec: dict, sol) -> np.ndarray:
        """The next pass's design: the static solution, or after a fallback its recovery's extrapolation
        (:mod:`casmbs.methods.eqsl.recovery`; not in the feasible end).

        A fallback whose MMA re-solve met the static limit is a plain step of the cycle, ``x_k+1 = F(x_k)`` by
        another solver: it counts as one of the recovery's steps (before, it was left out of the sequence,
        so that the next step spanned two cycles and the contraction was overestimated: full-grid slider-crank
        ``stress`` start 0, a re-solve at cycle 3 (13.45 mm), then 12.56 mm extrapolated by rho = 0.60 to 8.30
        mm, far past the fixed point 11.69 mm: 11 cycles, 12 simulations; with the re-solve counted, rho = 0.41
        and 13.45 -> 12.08 mm, as the SMALL start 0's 13.43 -> 12.07 mm)."""
        if sol.status == "fallback_least_excess":       # the jump to the least excess, not a step of the cycle
            self.recovery.after_fallback(sol.design)
            return sol.design
        if self.feas.phase != "cycle":
            self.recovery.cancel()
            return sol.design
        d, note = self.recovery.next_design(sol.design, self.n_static)
        if note is not None and note["taken"]:
            rec["recovery"] = note
            self.hooks.progress(f"eqsl/{self.formulation}: recovery after the fallback: static design "
                                f"{np.round(sol.design / MM, 3).tolist()} mm extrapolated to "
                                f"{np.round(d / MM, 3).tolist()} mm (Aitken, contraction {note['rho']:.3f})")
        return d

    def _simulate(self, it: int, d):
        """Step 2: the trajectory at ``d`` (pass 0: the start's), or None when the simulation fails."""
        try:
            if it == 0:
                return self.traj0
            cpu = time.process_time()
            traj = self.sim.run(d)
            self.sim_cpu = time.process_time() - cpu
            return traj
        except StepConvergenceError as exc:
            self.status, self.message = "simulation_failed", (
                f"simulation of the design of cycle {self.n_static} ({np.round(d / MM, 3).tolist()} mm) failed: "
                f"{exc}; returning the last simulated design")
            self.extra_failed = (d / MM).tolist()
            return None

    def _record(self, it: int, traj, d) -> tuple:
        """Step 3: the load cases of ``traj`` and the pass's record (mass, maximum, Eq. 19, the frame's)."""
        self.n_sims += 1
        _, vals = constraint_values(self.problem, self.formulation, traj)
        cases = self.cyc.cases(traj, self.idx)
        rec = {"iteration": it, "mass_kg": float(self.system.structural_mass(d)),
               "max_constraint_mm": float(vals.max() / MM),
               "eq19": None if self.g_prev is None else esl.eq19(cases.g, self.g_prev, self.opts["eq19"]),
               "inner_iterations": 0, "design_mm": (d * 1e3).tolist(), "design_si": np.asarray(d, float).tolist(),
               "dynamic_simulations": self.n_sims,
               "simulation_wall_time_s": float(traj.stats.get("wall_time_s", 0.0)),
               "simulation_cpu_s": float(self.sim_cpu)}
        rec.update(self.cyc.record(traj, self.idx, cases))
        if rec["eq19"] is not None:
            self.eq19s.append(rec["eq19"])
        rec["phase"] = self.feas.phase
        rec["static_limit_mm"] = None
        return rec, cases

    def _verdict(self, rec: dict) -> float:
        """Step 4 and the feasible end: sets the stop status, or returns the static limit of step 5 (m)."""
        feas, opts, e19 = self.feas, self.opts, rec["eq19"]
        limit_k = self.form.limit
        if feas.phase == "feasible_end":
            verdict = feas.after_pass(rec["max_constraint_mm"] * MM)
            if verdict == "met":
                ends = {"max_cycles": ("max_cycles", False), "oscillation": ("oscillation", True)}
                self.status, self.success = ends.get(feas.trigger, ("converged", True))
                self.message = self.fixed_point_msg + "; " + feas.summary()
            elif verdict == "not_met":
                self.status, self.message = "feasible_end_not_met", self.fixed_point_msg + "; " + feas.summary()
            else:
                limit_k = feas.static_limit
        elif e19 is not None and e19 < opts["epsilon"]:
            self.fixed_point_msg = (f"Eq. (19) ({opts['eq19']}) = {e19:.3e} < {opts['epsilon']} after "
                                    f"{self.n_static} cycles: a fixed point of the ESL cycle, not a certificate of "
                                    f"optimality for the dynamic problem")
            if feas.starts(rec["max_constraint_mm"] * MM):
                limit_k = feas.static_limit
                self.hooks.progress(f"eqsl/{self.formulation}: {feas.start_note()}")
            else:
                self.status, self.success, self.message = "converged", True, self.fixed_point_msg
        elif feas.enabled and (osc := period_two([c["design_si"] for c in self.cycles] + [rec["design_si"]])):
            limit_k = self._oscillation_end(rec, osc)
        elif self.n_static >= opts["max_cycles"]:
            self.fixed_point_msg = f"no convergence by Eq. (19) in {opts['max_cycles']} cycles (last {e19})"
            if feas.starts(rec["max_constraint_mm"] * MM, trigger="max_cycles"):
                limit_k = feas.static_limit
                self.hooks.progress(f"eqsl/{self.formulation}: {feas.start_note()}")
            else:
                self.status, self.message = "max_cycles", self.fixed_point_msg
        return limit_k

    def _oscillation_end(self, rec: dict, osc: dict) -> float:
        """A period-2 oscillation at ``rec``'s pass: the lightest feasible simulated design, else the feasible end
        (:mod:`casmbs.methods.eqsl.oscillation`); returns the static limit of step 5 (m)."""
        records = self.cycles + [rec]
        best = lightest_feasible(records, self.feas.feasible)
        self.oscillation = {**osc, "rule": OSCILLATION_RULE, "returned_pass": best}
        self.fixed_point_msg = (f"no fixed point: a period-2 oscillation from pass {osc['pass'] - 2} to {osc['pass']} "
                                f"(back within {osc['return_distance']:.1e}, steps of {osc['step']:.1e}; Eq. (19) "
                                f"{rec['eq19']:.3e})")
        if best is not None:
            self.returned = best
            self.status, self.success = "oscillation", True
            self.message = (self.fixed_point_msg + f"; the lightest simulated design within the limit is returned, "
                            f"pass {best} ({records[best]['mass_kg']:.5f} kg, {records[best]['max_constraint_mm']:.5f} "
                            f"mm)")
            return self.form.limit
        if self.feas.starts(rec["max_constraint_mm"] * MM, trigger="oscillation"):
            self.hooks.progress(f"eqsl/{self.formulation}: {self.fixed_point_msg}; {self.feas.start_note()}")
            return self.feas.static_limit
        return self.form.limit

    def _static_step(self, rec: dict, cases, limit_k: float, it: int):
        """Step 5: the static problem under the load cases and the limit ``limit_k`` (m), with its fallback
        (option ``static_fallback``); a failure sets the status."""
        cpu = time.process_time()
        sol = self.static.solve(cases, limit_k)
        if not sol.success and self.opts["static_fallback"] == "on":
            sol = self._fallback(rec, cases, limit_k, sol)
        cpu = time.process_time() - cpu
        rec["static_limit_mm"] = limit_k / MM
        self.n_static += 1
        log.info("static problem %d: %s, %d iterations, %.3f s (CPU %.3f s), mass %.5f kg", self.n_static,
                 sol.status, sol.iterations, sol.wall_time_s, cpu, sol.mass_kg)
        self.inner += sol.iterations
        rec.update({"inner_iterations": sol.iterations, "static_status": sol.status,
                    "static_wall_time_s": sol.wall_time_s, "static_cpu_s": cpu, "static_mass_kg": sol.mass_kg})
        if sol.static_max_constraint_mm is not None:
            rec["static_max_constraint_mm"] = sol.static_max_constraint_mm
        if not sol.success:
            self.status = f"static_{sol.status}"
            feasible_end = self.feas.phase == "feasible_end"
            if feasible_end:
                self.feas.outcome = f"stopped: the static problem under the static limit {limit_k / MM:.5f} mm failed"
            self.message = (f"static problem of cycle {self.n_static} failed ({sol.status}), under the ESLs of pass "
                            f"{it}; its last iterate {np.round(sol.design / MM, 4).tolist()} mm, active bounds "
                            f"there: {active_bounds(self.problem, sol.design)}; returning the last simulated design")
            if feasible_end:
                self.message = self.fixed_point_msg + "; " + self.feas.summary() + "; " + self.message
            self.last_failed = (sol.design / MM).tolist()
        return sol

    def _fallback(self, rec: dict, cases, limit_k: float, failed):
        """The static problem that failed (``failed``) re-solved by MMA on the reduced problem (``static_driver=mma``:
        its own iterate); a finite iterate that misses the static limit is taken as the least-excess design.

        Why: under the ESLs of a start far from the optimum the static problem can have no feasible
        design within the bounds (the slider-crank's stress from a 4 mm rod: 2.2 x the allowable at
        the upper bounds under those loads), and Ipopt on the full NLP then stops at its iteration
        limit anywhere. MMA's elastic subproblem ends near the least excess over the static limit,
        and the next pass's simulation, under fresh ESLs, judges that design as any other.
        """
        if self.static.driver == "mma":
            sol, tried = failed, "the MMA static solve"
        else:
            tried = f"Ipopt ({failed.status}), then MMA on the reduced problem"
            try:
                sol = self.static.solve(cases, limit_k, solver=self.static.reduced(min(self.opts["max_iter"],
                                                                                        FALLBACK_MMA_ITER)))
            except (RuntimeError, ArithmeticError) as exc:      # e.g. a singular static matrix at a trial design
                return self._fallback_refused(rec, failed, f"{tried}: failed ({exc})")
            sol.iterations += failed.iterations
            sol.wall_time_s += failed.wall_time_s
        finite = np.all(np.isfinite(sol.design)) and np.isfinite(sol.mass_kg)
        note = f"{tried}: {sol.status}"
        simulated = rec.get("design_si")
        if not sol.success and finite and simulated is not None and np.allclose(sol.design, simulated, rtol=0,
                                                                                  atol=1e-9):
            return self._fallback_refused(rec, failed, note + "; its least-excess design is the design just "
                                                              "simulated" + NO_PROGRESS)
        if not sol.success and finite:
            note += (f"; its last iterate taken (static maximum {sol.static_max_constraint_mm:.6g} mm against the "
                     f"static limit {limit_k / MM:.6g} mm: the least excess MMA found)")
            sol.success, sol.status = True, "fallback_least_excess"
        elif sol.success:
            sol.status = f"fallback_{sol.status}"
        rec["static_fallback"] = note
        self.fallbacks.append({"cycle": self.n_static + 1, "note": note})
        log.info("static problem %d: fallback: %s", self.n_static + 1, note)
        self.hooks.progress(f"eqsl/{self.formulation}: static problem {self.n_static + 1} fell back: {note}")
        return sol

    def _fallback_refused(self, rec: dict, failed, note: str):
        """The fallback gave nothing to go on: the static problem's own failure stands (the cycle stops there)."""
        rec["static_fallback"] = note
        self.fallbacks.append({"cycle": self.n_static + 1, "note": note})
        self.hooks.progress(f"eqsl/{self.formulation}: static problem {self.n_static + 1}: no fallback: {note}")
        return failed

    def _progress(self, rec: dict, d) -> None:
        e19, c_bar = rec["eq19"], rec["static_limit_mm"]
        tag = "" if rec["phase"] == "cycle" else " (feasible end)"
        tight = "" if c_bar in (None, self.form.limit / MM) else f", static limit {c_bar:.5f} mm"
        self.hooks.progress(f"eqsl/{self.formulation} pass {rec['iteration']}{tag}: mass {rec['mass_kg']:.4f} kg, "
                            f"max {rec['max_constraint_mm']:.4f} mm, Eq.19 {'-' if e19 is None else f'{e19:.3e}'}, "
                            f"inner {rec['inner_iterations']}{tight}, design {np.round(d / MM, 2).tolist()} mm")

    def result(self, d) -> OptimizationResult:
        """The result at the returned design ``d``, with the run's record and (option ``kkt``) its KKT check."""
        cycles, opts, static = self.cycles, self.opts, self.static
        if cycles:      # the returned design's simulation: the last record, or the oscillation's choice
            ret = cycles[-1 if self.returned is None else self.returned]
            self.message += "; " + where_stopped(self.problem, d, ret["max_constraint_mm"], self.form.limit / MM,
                                          ret["iteration"])
        eqsl_wall = time.perf_counter() - self.t_start
        extra = {
            "eqsl_frame": self.frame, "eqsl_frame_requested": opts["eqsl_frame"], "eqsl_frame_reason": self.reason,
            "static_solves": self.n_static, "cycles": cycles, "eq19": self.eq19s, "eq19_reading": opts["eq19"],
            "epsilon": opts["epsilon"], "stiffness_state": opts["stiffness"],
            "eqsl_options": {k: v for k, v in opts.items() if k != "aggregation"},
            "static_nlp": {"variables": static.n_variables, "equalities": static.n_equalities,
                           "inequalities": static.n_inequalities, "load_cases": len(self.idx),
                           "driver": self.static_driver, "driver_choice": self.static_driver_choice,
                           "aggregation": aggregation_label(self.cyc)},
            **self.cyc.extra(),
            "feasibility_phase": self.feas.record(),
            "oscillation": self.oscillation,
            "no_feasible_design_found": (self.no_feasible.record() if self.status == "no_feasible_design_found"
                                         else None),
            "static_fallbacks": self.fallbacks,
            "fallback_recovery": self.recovery.record(),
            "eqsl_wall_time_s": eqsl_wall,
            "optimality_note": "EQSL fixed points are not optima of the dynamic problem in general (Stolpe 2014); "
                               "see 'kkt' for the check against the true dynamic problem",
        }
        if self.last_failed is not None:
            extra["last_static_iterate_mm"] = self.last_failed
        if self.extra_failed is not None:
            extra["failed_simulation_design_mm"] = self.extra_failed
        extra["kkt"] = self._kkt(d) if opts["kkt"] == "on" else dict(KKT_SKIPPED)
        return OptimizationResult(
            method="eqsl", formulation=self.form.name, success=self.success, status=self.status,
            message=self.message, design=d, mass_kg=float(self.system.structural_mass(d)), iterations=self.n_static,
            inner_iterations=self.inner, dynamic_simulations=self.n_sims, wall_time_s=eqsl_wall,
            history=[{k: c[k] for k in HISTORY_KEYS} for c in cycles], extra=extra)

    def _kkt(self, d) -> dict:
        from ...design.optimality import kkt_check
        self.hooks.progress(f"eqsl/{self.formulation}: KKT check of the final design against the dynamic problem ...")
        try:
            return kkt_check(self.problem, self.formulation, d, sim=self.sim)
        except (InputError, RuntimeError) as exc:   # the cycle's result stands without its check
            log.warning("KKT check failed: %s", exc)
            return {"error": f"{exc.__class__.__name__}: {exc}"}
