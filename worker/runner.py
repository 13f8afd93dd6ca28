"""Run one claimed calibration: the core's loop, wired to storage and Yade."""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from demcal import sensitivity
from demcal.calibration import (
    FAILED_EVALUATION_OBJECTIVE,
    WITHIN_NOISE,
    CalibrationProblem,
    EvaluationRecord,
    ReplayDiverged,
    SimulationOutcome,
    Simulator,
    SimulatorUnavailable,
    StoredEvaluation,
    calibrate,
)
from demcal.curves import BrazilianTest, LabTest, TriaxialCurves, mean_curves
from demcal.objective import LabTestWeights, ObjectiveSettings
from demcal.optimizer import AcceptedPoint as AcceptedPointRecord
from demcal.optimizer import OptimizerSettings
from demcal.presets import LoadingProtocol, SampleGeometry
from demcal.statuses import EvaluationStatus, JobStatus
from demcal.uncertainty import EvaluatedPoint, Uncertainty, estimate_uncertainty
from storage import queue
from storage.models import (
    AcceptedPoint,
    Calibration,
    Evaluation,
    JobKind,
)

log = logging.getLogger("demcal.worker")

# Below this fraction of bonds intact at the start of loading, the sample is
# a granular packing, not a rock: the fit is almost surely an artefact.
BOND_SURVIVAL_WARNING = 0.5

CANCELLED = "cancelled"
SHUTDOWN = "worker shutting down"
LEASE_LOST = "lease lost"
_SUCCESS_REASONS = {
    "converged": "converged: best R2 at or below the target",
    "max_evaluations": "evaluation limit reached",
    "max_chains": "all Markov chains done",
    WITHIN_NOISE: "stopped within the noise: the best R2 improved by no more than the expected floor over the "
                  "last optimizer.stop_within_noise_chains chains",
}


@dataclass(frozen=True)
class Job:
    problem: CalibrationProblem
    settings: OptimizerSettings
    sample: SampleGeometry
    independent_runs: int
    random_starts: bool
    uncertainty: dict
    """How the interval is found: the request's `uncertainty` (method, floor_multiple)."""
    loading: LoadingProtocol = LoadingProtocol()

    def run_settings(self, run: int) -> OptimizerSettings:
        return replace(self.settings, seed=self.settings.seed + run)

    def run_start(self, run: int) -> list[float]:
        return self.problem.start_point(self.settings.seed + run if self.random_starts else None)


def lab_tests_from_request(request: dict) -> list[LabTest]:
    return [
        LabTest(
            test["confining_pressure_mpa"],
            TriaxialCurves.from_lists(test["axial_strain"], test["deviatoric_stress_mpa"], test["volumetric_strain"]),
        )
        for test in request["tests"]
    ]


def brazilian_tests_from_request(request: dict) -> list[BrazilianTest]:
    # Jobs stored before Brazilian tests existed have none.
    return [BrazilianTest.from_dict(test) for test in request.get("brazilian_tests", [])]


def objective_from_request(request: dict) -> ObjectiveSettings:
    # Jobs stored before the objective was a choice have none: the thesis's R2 (and before test weights, the
    # triaxial tests' plain mean, which the default weights give).
    stored = dict(request.get("objective", {}))
    weights = LabTestWeights(**stored.pop("test_weights", {}))
    return ObjectiveSettings(**stored, test_weights=weights)


def uncertainty_from_request(request: dict) -> dict:
    # Jobs stored before the interval was a choice have none: the defaults.
    return request.get("uncertainty", {})


def replicates_from_request(request: dict) -> int:
    # Jobs stored before replicates existed ran on one packing.
    return request["sample"].get("replicates", 1)


def loading_from_request(request: dict) -> LoadingProtocol:
    # Jobs stored before the strain limit followed the lab ran to the thesis's fixed 0.7 %.
    return LoadingProtocol(**request.get("loading", {}))


def sample_from_request(request: dict) -> SampleGeometry:
    sample = request["sample"]
    return SampleGeometry(
        sample["width_mm"], sample["height_mm"], sample["mean_radius_mm"], sample["radius_fuzz"], sample["packing_seed"]
    )


def job_from_request(request: dict) -> Job:
    parameters = request["parameters"]
    problem = CalibrationProblem(
        lab_tests=lab_tests_from_request(request),
        brazilian_tests=brazilian_tests_from_request(request),
        bounds={name: (b["lower"], b["upper"]) for name, b in parameters.items()},
        start={name: b["start"] for name, b in parameters.items() if b.get("start") is not None},
        fixed=request.get("fixed", {}),
        objective=objective_from_request(request),
        replicates=replicates_from_request(request),
        stop_within_noise_chains=request["optimizer"].get("stop_within_noise_chains"),
        local_evaluations=uncertainty_from_request(request).get("local_evaluations", 0),
    )
    optimizer = request["optimizer"]
    settings = OptimizerSettings(
        method=optimizer.get("method", "gsa"),
        # Requests stored before demcal sampled GSA's visits as scipy does keep their sampler, to replay.
        visiting_distribution=optimizer.get("visiting_distribution", "student_t_legacy"),
        visiting_q=optimizer["visiting_q"],
        acceptance_q=optimizer["acceptance_q"],
        initial_temperature=optimizer["initial_temperature"],
        max_chains=optimizer["max_chains"],
        seed=optimizer["seed"],
        target_objective=optimizer["target_r2"],
        max_evaluations=optimizer["max_evaluations"],
        # Exact: a job stored before it existed proposes the same points with it, so resumes use it too.
        early_stopping=optimizer.get("early_stopping", True),
    )
    return Job(problem, settings, sample_from_request(request), optimizer.get("independent_runs", 1),
               optimizer.get("random_starts", False), uncertainty_from_request(request), loading_from_request(request))


def _first_failed(runs: list[SimulationOutcome]) -> SimulationOutcome | None:
    return next((o for o in runs if o.failure or o.curves is None), None)


def _runs_summary(runs: list[SimulationOutcome], scored: bool) -> dict:
    """What a test's row says of its simulations: status, the first failure, the slowest run, replicate 0's
    diagnostics."""
    stopped = any(o.stopped_early for o in runs)
    failed = None if stopped else _first_failed(runs)
    status = EvaluationStatus.SUCCEEDED if scored else \
        EvaluationStatus.STOPPED_EARLY if stopped else EvaluationStatus.FAILED
    return {
        "status": status,
        "cpu_seconds": sum(o.cpu_seconds or 0.0 for o in runs),
        "failure_reason": failed.failure if failed else None,
        "duration_s": max(o.duration_s for o in runs),
        "diagnostics": runs[0].diagnostics,
        "log_tail": (failed.log_tail or None) if failed else None,
    }


def brazilian_rows(record: EvaluationRecord) -> list[dict]:
    """Per Brazilian lab test: its score, and every replicate disc's strength, load curve and diagnostics."""
    discs = [o for o in record.outcomes if o.brazilian]
    return [{
        "lab_tensile_strength_mpa": score.lab_tensile_strength_mpa if score else None,
        "simulated_tensile_strength_mpa": score.simulated_tensile_strength_mpa if score else None,
        "r2": score.r2 if score else None,
        **_runs_summary(discs, score is not None),
        "replicates": [{"replicate": o.replicate,
                        "tensile_strength_mpa": o.disc.tensile_strength_mpa if o.curves is not None else None,
                        "curve": o.disc.curve_lists() if o.curves is not None else None,
                        "failure_reason": o.failure, "duration_s": o.duration_s, "diagnostics": o.diagnostics}
                       for o in discs],
    } for score in record.brazilian_scores]


def evaluation_row(calibration_id: int, run: int, record: EvaluationRecord, lab_tests: list[LabTest]) -> Evaluation:
    """Per lab test: its scores, and the diagnostics of every replicate simulation of its σ3."""
    tests, scored_curves, replicate_curves = [], [], []
    for test, score in zip(lab_tests, record.scores, strict=True):
        runs = [o for o in record.outcomes
                if not o.brazilian and o.confining_pressure_mpa == test.confining_pressure_mpa]
        tests.append({
            "confining_pressure_mpa": test.confining_pressure_mpa,
            "r2": score.r2 if score else None,
            "r2_deviatoric_stress": score.r2_deviatoric_stress if score else None,
            "r2_volumetric_strain": score.r2_volumetric_strain if score else None,
            "peak_stress_term": score.peak_stress_term if score else None,
            **_runs_summary(runs, score is not None),
            "replicates": [{"replicate": o.replicate, "r2": score.replicate_r2[i] if score else None,
                            "failure_reason": o.failure, "duration_s": o.duration_s, "diagnostics": o.diagnostics}
                           for i, o in enumerate(runs)] if record.replicates > 1 else [],
        })
        if record.stopped_early:
            # The curves so far of the one packing an evaluation that stops early has.
            scored_curves.append(runs[0].triaxial.to_lists() if runs[0].curves is not None else None)
        else:
            scored_curves.append(None if _first_failed(runs) else mean_curves([o.triaxial for o in runs]).to_lists())
        replicate_curves.append([o.triaxial.to_lists() if o.curves is not None else None for o in runs])
    return Evaluation(
        calibration_id=calibration_id,
        run=run,
        run_index=record.index,
        optimizer_fields=record.optimizer_fields,
        parameters=record.parameters,
        microparameters=record.microparameters,
        objective=record.objective,
        objective_lower_bound=record.objective_lower_bound,
        cpu_seconds=record.cpu_seconds,
        replicate_noise=record.replicate_noise,
        status=EvaluationStatus.FAILED if record.failure else
        EvaluationStatus.STOPPED_EARLY if record.stopped_early else EvaluationStatus.SUCCEEDED,
        failure_reason=record.failure,
        tests=tests,
        brazilian_tests=brazilian_rows(record),
        simulated_curves=scored_curves,
        replicate_curves=replicate_curves if record.replicates > 1 else None,
        duration_s=record.duration_s,
    )


def run_totals(evaluations: list[Evaluation]) -> dict:
    """A run's running totals from its stored evaluations (none for a new run)."""
    scored = [(e, e.objective) for e in evaluations if e.objective is not None]
    best = min(scored, key=lambda pair: pair[1])[0] if scored else None
    return {
        "evaluations_done": len(evaluations),
        "failed_evaluations": sum(e.status == EvaluationStatus.FAILED for e in evaluations),
        "stopped_early_evaluations": sum(e.status == EvaluationStatus.STOPPED_EARLY for e in evaluations),
        "best_r2": best.objective if best else None,
        "best_parameters": best.parameters if best else None,
        "best_evaluation_index": best.index if best else None,
    }


def bond_warnings(record: EvaluationRecord, index: int) -> dict[str, str]:
    """For each σ3 whose sample lost most bonds before loading: a key that is the same at every
    evaluation (the calibration keeps the first warning per key), and the warning."""
    warnings = {}
    for outcome in record.outcomes:
        created = outcome.diagnostics.get("bonds_created")
        intact = outcome.diagnostics.get("bonds_at_loading_start")
        if created and intact is not None and intact / created < BOND_SURVIVAL_WARNING:
            test = "Brazilian discs" if outcome.brazilian else f"σ3 = {outcome.confining_pressure_mpa:g} MPa: samples"
            key = f"{test} lose most bonds before loading"
            warnings[key] = (f"{key} (evaluation {index}: {intact} of {created} intact); the fit may describe "
                             "a granular packing, not a bonded rock")
    return warnings


def run_calibration(
    sessions: sessionmaker[Session],
    calibration_id: int,
    worker_id: str,
    make_simulator: Callable[[SampleGeometry, LoadingProtocol], Simulator],
    lease_s: float,
    shutdown: threading.Event,
) -> str:
    """Run a claimed calibration's independent runs to their end; returns the status it was left in."""
    with sessions() as session:
        request = session.get_one(Calibration, calibration_id).request
        stored = session.scalars(select(Evaluation).where(Evaluation.calibration_id == calibration_id)
                                 .order_by(Evaluation.run, Evaluation.run_index)).all()
        accepted_runs = session.scalars(select(AcceptedPoint.run)
                                        .where(AcceptedPoint.calibration_id == calibration_id)).all()
    job = job_from_request(request)
    names = job.problem.names
    replays = {run: [StoredEvaluation(tuple(e.parameters[n] for n in names), e.objective, e.replicate_noise,
                                      e.objective_lower_bound)
                     for e in stored if e.run == run] for run in range(job.independent_runs)}
    queue.start_runs(sessions, calibration_id, [
        {"run": run, "seed": job.run_settings(run).seed, "start": dict(zip(names, job.run_start(run), strict=True)),
         **run_totals([e for e in stored if e.run == run]), "stop_reason": None}
        for run in range(job.independent_runs)
    ])
    if stored:
        log.info("calibration %s: resuming after %d stored evaluations", calibration_id, len(stored))
    simulator = make_simulator(job.sample, job.loading)
    lease = _LeaseKeeper(sessions, calibration_id, worker_id, lease_s)
    # One lock for this calibration's writes: its runs update the same row.
    writes = threading.Lock()

    def should_stop() -> str | None:
        if shutdown.is_set():
            return SHUTDOWN
        if lease.lost.is_set():
            return LEASE_LOST
        if queue.cancel_requested(sessions, calibration_id):
            return CANCELLED
        return None

    def one_run(run: int) -> str:
        accepted_already = accepted_runs.count(run)
        accepted_seen = 0

        def on_evaluation(record: EvaluationRecord) -> None:
            if shutdown.is_set():
                raise _Abandon()  # its simulations were killed: not a result to keep
            with writes:
                index = queue.store_evaluation(
                    sessions, evaluation_row(calibration_id, run, record, job.problem.lab_tests))
                for key, warning in bond_warnings(record, index).items():
                    queue.add_warning(sessions, calibration_id, warning, key)
            log.info("calibration %s: evaluation %d (run %d #%d) R2=%s (%.1f s)%s", calibration_id, index, run,
                     record.index, record.objective, record.duration_s,
                     f" failed: {record.failure}" if record.failure else
                     f" stopped early: R2 ≥ {record.objective_lower_bound:.4g}" if record.stopped_early else "")

        def on_accept(point: AcceptedPointRecord) -> None:
            nonlocal accepted_seen
            accepted_seen += 1
            if accepted_seen <= accepted_already:
                return  # stored before the interruption; met again while replaying
            with writes:
                with sessions() as session:
                    evaluation_index = session.scalar(select(Evaluation.index).where(
                        Evaluation.calibration_id == calibration_id, Evaluation.run == run,
                        Evaluation.run_index == point.evaluation_index))
                queue.store_accepted_point(sessions, AcceptedPoint(
                    calibration_id=calibration_id, run=run, evaluation_index=evaluation_index,
                    optimizer_fields=point.fields, objective=point.objective,
                    parameters=dict(zip(names, point.x, strict=True)),
                ))

        try:
            result = calibrate(job.problem, simulator, job.run_settings(run), on_evaluation, on_accept,
                               should_stop, replays[run], job.run_start(run))
            reason = result.stop_reason
            if reason in _SUCCESS_REASONS and result.best_objective >= FAILED_EVALUATION_OBJECTIVE:
                reason = f"{_SUCCESS_REASONS[reason]}, but no evaluation succeeded"
        except _Abandon:
            reason = SHUTDOWN
        except SimulatorUnavailable as error:
            # Not the calibration's fault: give it back for a worker whose simulations can run, and stop this one.
            log.error("calibration %s run %d: %s; giving the calibration back", calibration_id, run, error)
            shutdown.set()
            reason = SHUTDOWN
        except ReplayDiverged as error:
            reason = f"could not resume: {error}"
        except Exception as error:  # a bug or a broken environment: record it, keep the worker alive
            log.exception("calibration %s run %d failed", calibration_id, run)
            reason = f"{type(error).__name__}: {error}"
        if reason not in (SHUTDOWN, LEASE_LOST):
            with writes:
                queue.finish_run(sessions, calibration_id, run, reason)
        return reason

    lease.start()
    try:
        if job.independent_runs == 1:
            reasons = [one_run(0)]
        else:
            with ThreadPoolExecutor(max_workers=job.independent_runs,
                                    thread_name_prefix=f"cal{calibration_id}") as pool:
                reasons = list(pool.map(one_run, range(job.independent_runs)))
    finally:
        lease.stop()

    if SHUTDOWN in reasons or LEASE_LOST in reasons:
        if LEASE_LOST not in reasons:
            queue.release_lease(sessions, calibration_id, worker_id)
        return JobStatus.RUNNING
    if CANCELLED in reasons:
        status, reason = JobStatus.CANCELLED, "cancelled by request"
    elif any(r in _SUCCESS_REASONS for r in reasons):
        status = JobStatus.SUCCEEDED
        reason = "; ".join(sorted({_SUCCESS_REASONS.get(r, r) for r in reasons}))
    else:
        status, reason = JobStatus.FAILED, "; ".join(sorted(set(reasons)))
    uncertainty = calibration_uncertainty(sessions, calibration_id, job)
    queue.finish(sessions, calibration_id, status, reason, uncertainty.to_dict())
    log.info("calibration %s %s: %s", calibration_id, status, reason)
    return status


def calibration_uncertainty(sessions: sessionmaker[Session], calibration_id: int, job: Job) -> Uncertainty:
    """From every evaluation of every run: the runs explore the same problem."""
    points = [EvaluatedPoint(index, parameters, objective, dispersion)
              for index, parameters, objective, dispersion in queue.evaluated_points(sessions, calibration_id)]
    return estimate_uncertainty(points, job.problem.bounds, job.problem.replicates, job.problem.lab_noise,
                                **{k: v for k, v in job.uncertainty.items() if k in ("method", "floor_multiple")})


def run_job(
    sessions: sessionmaker[Session],
    job_id: int,
    worker_id: str,
    make_simulator: Callable[[SampleGeometry, LoadingProtocol], Simulator],
    lease_s: float,
    shutdown: threading.Event,
) -> str:
    with sessions() as session:
        kind = session.get_one(Calibration, job_id).kind
    run = run_sensitivity_job if kind == JobKind.SENSITIVITY else run_calibration
    return run(sessions, job_id, worker_id, make_simulator, lease_s, shutdown)


def run_sensitivity_job(
    sessions: sessionmaker[Session],
    job_id: int,
    worker_id: str,
    make_simulator: Callable[[SampleGeometry, LoadingProtocol], Simulator],
    lease_s: float,
    shutdown: threading.Event,
) -> str:
    """Evaluate the sweep plan in order; a resumed job starts after its last stored point."""
    with sessions() as session:
        job = session.get_one(Calibration, job_id)
        request, done = job.request, job.evaluations_done
    lab_tests = lab_tests_from_request(request)
    simulator = make_simulator(sample_from_request(request), loading_from_request(request))
    points = sensitivity.plan(request["base"], request["sweeps"], request["repeats"],
                              request.get("repeat_nudge_relative", 0.0))
    # A sweep is one "run" to the storage's running totals; a resumed job keeps the totals it has.
    queue.start_runs(sessions, job_id, [{"run": 0, "seed": 0, "start": {}, **run_totals([]), "stop_reason": None}])
    lease = _LeaseKeeper(sessions, job_id, worker_id, lease_s)

    def on_evaluation(record: EvaluationRecord) -> None:
        if shutdown.is_set():
            raise _Abandon()
        index = queue.store_evaluation(sessions, evaluation_row(job_id, 0, record, lab_tests))
        for key, warning in bond_warnings(record, index).items():
            queue.add_warning(sessions, job_id, warning, key)
        log.info("sensitivity %s: point %d/%d %s R2=%s", job_id, record.index + 1, len(points), record.parameters,
                 record.objective)

    def should_stop() -> str | None:
        if shutdown.is_set() or lease.lost.is_set():
            return SHUTDOWN
        return CANCELLED if queue.cancel_requested(sessions, job_id) else None

    lease.start()
    try:
        reason = sensitivity.run_sensitivity(lab_tests, simulator, points, on_evaluation, should_stop, done,
                                             objective_from_request(request), replicates_from_request(request))
    except _Abandon:
        reason = SHUTDOWN
    except Exception as error:
        log.exception("sensitivity %s failed", job_id)
        queue.finish(sessions, job_id, JobStatus.FAILED, f"{type(error).__name__}: {error}")
        return JobStatus.FAILED
    finally:
        lease.stop()
    if reason == SHUTDOWN:
        if not lease.lost.is_set():
            queue.release_lease(sessions, job_id, worker_id)
        return JobStatus.RUNNING
    status = JobStatus.CANCELLED if reason == CANCELLED else JobStatus.SUCCEEDED
    queue.finish(sessions, job_id, status, "cancelled by request" if reason == CANCELLED else
                 f"all {len(points)} points evaluated")
    return status


class _Abandon(Exception):
    pass


class _LeaseKeeper:
    """Renews the lease from a thread while the calibration runs."""

    def __init__(self, sessions, calibration_id: int, worker_id: str, lease_s: float):
        self._args = (sessions, calibration_id, worker_id, lease_s)
        self._interval = lease_s / 3.0
        self._stop = threading.Event()
        self.lost = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"lease-{calibration_id}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            try:
                if not queue.renew_lease(*self._args):
                    self.lost.set()
                    return
            except Exception:  # a busy database: try again at the next beat
                log.exception("lease renewal failed")
