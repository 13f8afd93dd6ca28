"""Run one claimed job: one skeleton (lease, stop, store, finish) and a strategy per job kind.

`run_job` holds what every job shares: it reads the job back (`storage.queue`),
keeps its lease from a thread, answers "should this stop?" (shutdown, lease
lost, cancel), stores each evaluation with its warnings, and ends the job, or
gives it back to the queue when it was interrupted so that a later worker
resumes it by replay. A cancel reaches the simulations in flight: the lease
thread sees it within `CANCEL_POLL_S` and kills them (locally or on Dask), and
the killed evaluation is not kept. A strategy (`run_calibration`, `run_sensitivity`) only
turns the stored request into the core's loop and says how the job ended.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, replace
from functools import partial
from typing import Callable, Iterator, TypeVar

from sqlalchemy.orm import Session, sessionmaker

from demcal import sensitivity
from demcal.bonds import bond_warnings
from demcal.calibration import (
    FAILED_EVALUATION_R2,
    WITHIN_NOISE,
    EvaluationRecord,
    ReplayDiverged,
    SimulatorUnavailable,
    StoredEvaluation,
    calibrate,
)
from demcal.curves import LabTest, TriaxialCurves
from demcal.executor import ReportsProgress, Simulator
from demcal.labtests import BrazilianTest
from demcal.observations import observation, posterior_uncertainty
from demcal.optimizer import Acceptance, on_cheap_sample
from demcal.optimizers import optimizer_method
from demcal.presets import LoadingProtocol, SampleGeometry
from demcal.statuses import JobStatus
from demcal.storage import queue
from demcal.storage.database import DATABASE_UNAVAILABLE, retry_while_unavailable
from demcal.storage.models import JobKind
from demcal.storage.records import evaluation_row, run_totals
from demcal.surrogate import Observation
from demcal.uncertainty import SURROGATE_POSTERIOR, EvaluatedPoint, Uncertainty, estimate_uncertainty
from demcal.worker.executors import MakeSimulator
from demcal.worker.requests import CalibrationJob, job_from_request, sensitivity_job_from_request

T = TypeVar("T")
log = logging.getLogger("demcal.worker")

CANCELLED = "cancelled"
SHUTDOWN = "worker shutting down"
LEASE_LOST = "lease lost"
INTERRUPTED = (SHUTDOWN, LEASE_LOST)
"""Not the job's end: the job goes back to the queue (its lease released, unless lost) and resumes by replay."""
DATABASE_PATIENCE_S = 120.0
"""How long a worker keeps trying a write while the database does not answer (a restart takes seconds)."""
_SUCCESS_REASONS = {
    "converged": "converged: best R2 at or below the target",
    "max_evaluations": "evaluation limit reached",
    "max_chains": "all Markov chains done",
    WITHIN_NOISE: "stopped within the noise: the best R2 improved by no more than the expected floor over the "
                  "last optimizer.stop_within_noise_chains chains",
}

CANCEL_POLL_S = 2.0
"""How often a running job looks for a cancel request, to kill its simulations in flight."""


class WorkerShutdown(threading.Event):
    """The worker's stop (SIGTERM, SIGINT): once set, the running job stops, and its simulations in flight are
    killed at once by the job's own `JobContext.kill_simulations`, the one list of simulators a worker keeps."""

    def __init__(self) -> None:
        super().__init__()
        self._kill: Callable[[], None] = lambda: None

    def set(self) -> None:
        super().set()
        self._kill()

    @contextmanager
    def killing(self, kill: Callable[[], None]) -> Iterator[None]:
        """While the block runs, setting the shutdown also calls `kill`."""
        self._kill = kill
        try:
            yield
        finally:
            self._kill = lambda: None


@dataclass(frozen=True)
class Ending:
    """How a strategy's job ended: its status, its reason and (calibrations) its interval."""

    status: str
    reason: str
    uncertainty: dict | None = None


class JobContext:
    """What the skeleton gives a strategy: the stored job, a simulator, stop and store."""

    def __init__(self, sessions: sessionmaker[Session], job_id: int, stored: queue.StoredJob,
                 make_simulator: MakeSimulator, shutdown: threading.Event, lease: _LeaseKeeper):
        self.sessions, self.job_id, self.stored = sessions, job_id, stored
        self._make_simulator, self.shutdown, self._lease = make_simulator, shutdown, lease
        self._simulators: list[Simulator] = []
        # One lock for this job's writes: its runs update the same row.
        self.writes = threading.Lock()

    def make_simulator(self, sample: SampleGeometry, loading: LoadingProtocol) -> Simulator:
        simulator = self._make_simulator(sample, loading)
        self._simulators.append(simulator)
        return simulator

    def kill_simulations(self) -> None:
        """Kill the job's simulations in flight (a cancel request, or the worker's shutdown)."""
        for simulator in self._simulators:
            simulator.terminate_all()

    def simulations_in_flight(self) -> list[dict]:
        """What the job's simulators run now (`demcal.executor.ReportsProgress`; Dask's tasks are not seen)."""
        return [asdict(progress) for simulator in list(self._simulators) if isinstance(simulator, ReportsProgress)
                for progress in simulator.in_flight()]

    def should_stop(self) -> str | None:
        if self.shutdown.is_set():
            return SHUTDOWN
        if self._lease.lost.is_set():
            return LEASE_LOST
        if self._lease.cancelled.is_set():
            return CANCELLED
        try:
            if queue.cancel_requested(self.sessions, self.job_id):
                return CANCELLED
        except DATABASE_UNAVAILABLE:
            pass  # the lease thread keeps asking, and kills the simulations when a cancel comes
        return None

    def write(self, what: str, action: Callable[[], T]) -> T:
        """One of the job's writes, under its lock, tried again across a database outage."""
        with self.writes:
            return retry_while_unavailable(action, DATABASE_PATIENCE_S, f"job {self.job_id}: {what}")

    def store(self, record: EvaluationRecord, run: int, lab_tests: list[LabTest]) -> int:
        """Commit an evaluation and its warnings; returns its job-wide index."""
        # Simulations killed by a shutdown or a cancel: not a result to keep (one that ended before is kept).
        if self.shutdown.is_set():
            raise _Abandon(SHUTDOWN)
        if self._lease.cancelled.is_set() and record.failure:
            raise _Abandon(CANCELLED)
        try:
            # A simulation's result is the costly thing to lose: kept through an outage, under the job's lease.
            index = self.write("storing an evaluation", lambda: queue.store_evaluation(
                self.sessions, evaluation_row(self.job_id, run, record, lab_tests), self._lease.worker_id))
        except queue.LeaseLost:
            self._lease.lost.set()
            raise _Abandon(LEASE_LOST) from None
        for key, warning in bond_warnings(record, index).items():
            self.write("a warning", partial(queue.add_warning, self.sessions, self.job_id, warning, key))
        return index


def run_job(
    sessions: sessionmaker[Session],
    job_id: int,
    worker_id: str,
    make_simulator: MakeSimulator,
    lease_s: float,
    shutdown: threading.Event,
) -> str:
    """Run a claimed job to its end; returns the status it was left in (RUNNING: given back to the queue)."""
    stored = queue.load_job(sessions, job_id)
    strategy = run_sensitivity if stored.kind == JobKind.SENSITIVITY else run_calibration
    lease = _LeaseKeeper(sessions, job_id, worker_id, lease_s)
    context = JobContext(sessions, job_id, stored, make_simulator, shutdown, lease)
    lease.on_cancel, lease.in_flight = context.kill_simulations, context.simulations_in_flight
    lease.start()
    kills_on_shutdown = shutdown.killing(context.kill_simulations) if isinstance(shutdown, WorkerShutdown) \
        else nullcontext()
    try:
        with kills_on_shutdown:
            ending = strategy(context)
    except _Abandon as stop:
        ending = cancelled() if stop.reason == CANCELLED else stop.reason
    except DATABASE_UNAVAILABLE as error:  # not the job's fault: give it back, to be resumed by replay
        log.warning("%s %s: the database is unavailable (%s); giving the job back", stored.kind, job_id,
                    type(error).__name__)
        ending = LEASE_LOST
    except Exception as error:  # a bug or a broken environment: record it, keep the worker alive
        log.exception("%s %s failed", stored.kind, job_id)
        ending = Ending(JobStatus.FAILED, f"{type(error).__name__}: {error}")
    finally:
        lease.stop()
    if isinstance(ending, str):  # one of INTERRUPTED
        if not lease.lost.is_set():
            try:
                queue.release_lease(sessions, job_id, worker_id)
            except DATABASE_UNAVAILABLE:
                pass  # the lease runs out instead
        return JobStatus.RUNNING
    retry_while_unavailable(lambda: queue.finish(sessions, job_id, ending.status, ending.reason, ending.uncertainty),
                            DATABASE_PATIENCE_S, f"job {job_id}: finishing")
    log.info("%s %s %s: %s", stored.kind, job_id, ending.status, ending.reason)
    return ending.status


def cancelled(uncertainty: dict | None = None) -> Ending:
    return Ending(JobStatus.CANCELLED, "cancelled by request", uncertainty)


def run_calibration(context: JobContext) -> Ending | str:
    """The job's independent runs side by side, each `demcal.calibration.calibrate` resumed by replay."""
    job = job_from_request(context.stored.request)
    names = job.problem.names
    evaluations = context.stored.evaluations
    method = optimizer_method(job.settings.method)
    models_features = getattr(method.optimizer, "models_features", False)
    curves = queue.evaluation_curves(context.sessions, context.job_id) if models_features and evaluations else []
    replays = {run: stored_evaluations(job, [e for e in evaluations if e.run == run], curves)
               for run in range(job.independent_runs)}
    simulator = context.make_simulator(job.sample, job.loading)
    # A method that sizes itself by the executor (the bayesian round) is sized at the job's first start and the
    # result recorded in its runs: a resumed job replays the same rounds on whatever executor it meets.
    sized = job.settings.own(method.settings).sized_for(simulator.max_parallel_simulations,
                                                        job.simulations_per_point)
    queue.start_runs(context.sessions, context.job_id, [
        {"run": run, "seed": job.run_settings(run).seed, "start": dict(zip(names, job.run_start(run), strict=True)),
         **run_totals([e for e in evaluations if e.run == run]), "stop_reason": None,
         "method_settings": sized.model_dump(mode="json")}
        for run in range(job.independent_runs)
    ])
    recorded = {r["run"]: r.get("method_settings") for r in context.stored.runs}
    # Two fidelities (the bayesian method's low_fidelity_scale): the cheap sample, the same spheres in a smaller prism.
    cheap = sized.cheap_sample()
    low_fidelity_simulator = context.make_simulator(job.sample.scaled(cheap[0]), job.loading) if cheap else None
    if evaluations:
        log.info("calibration %s: resuming after %d stored evaluations", context.job_id, len(evaluations))

    def one_run(run: int) -> str:
        accepted_already = context.stored.accepted_per_run.get(run, 0)
        accepted_seen = 0

        def on_evaluation(record: EvaluationRecord) -> None:
            index = context.store(record, run, job.problem.lab_tests)
            log.info("calibration %s: evaluation %d (run %d #%d) R2=%s (%.1f s)%s", context.job_id, index, run,
                     record.index, record.r2, record.duration_s,
                     f" failed: {record.failure}" if record.failure else
                     f" stopped early: R2 ≥ {record.r2_lower_bound:.4g}" if record.stopped_early else "")

        def on_accept(point: Acceptance) -> None:
            nonlocal accepted_seen
            accepted_seen += 1
            if accepted_seen <= accepted_already:
                return  # stored before the interruption; met again while replaying
            context.write("storing an accepted point", lambda: queue.store_accepted_point(
                context.sessions, context.job_id, run, point.evaluation_index, point.r2,
                dict(zip(names, point.x, strict=True)), point.fields))

        try:
            own = method.settings.model_validate(recorded[run]) if recorded.get(run) else sized
            settings = replace(job.run_settings(run), method_settings=own)
            result = calibrate(job.problem, simulator, settings, on_evaluation, on_accept,
                               context.should_stop, replays[run], job.run_start(run), low_fidelity_simulator)
            reason = result.stop_reason
            if reason in _SUCCESS_REASONS and result.best_r2 >= FAILED_EVALUATION_R2:
                reason = f"{_SUCCESS_REASONS[reason]}, but no evaluation succeeded"
        except _Abandon as stop:
            reason = stop.reason
        except SimulatorUnavailable as error:
            # Not the calibration's fault: give it back for a worker whose simulations can run, and stop this one.
            log.error("calibration %s run %d: %s; giving the calibration back", context.job_id, run, error)
            context.shutdown.set()
            reason = SHUTDOWN
        except ReplayDiverged as error:
            reason = f"could not resume: {error}"
        except DATABASE_UNAVAILABLE as error:  # beyond the writes' patience: the job is given back, not failed
            log.warning("calibration %s run %d: the database is unavailable (%s)", context.job_id, run,
                        type(error).__name__)
            reason = LEASE_LOST
        except Exception as error:  # one run's bug or broken environment: the other runs go on
            log.exception("calibration %s run %d failed", context.job_id, run)
            reason = f"{type(error).__name__}: {error}"
        if reason not in INTERRUPTED:
            context.write("finishing a run", lambda: queue.finish_run(context.sessions, context.job_id, run, reason))
        return reason

    if job.independent_runs == 1:
        reasons = [one_run(0)]
    else:
        with ThreadPoolExecutor(max_workers=job.independent_runs,
                                thread_name_prefix=f"cal{context.job_id}") as pool:
            reasons = list(pool.map(one_run, range(job.independent_runs)))

    interrupted = [r for r in reasons if r in INTERRUPTED]
    if interrupted:
        return LEASE_LOST if LEASE_LOST in interrupted else SHUTDOWN
    uncertainty = calibration_uncertainty(context, job).to_dict()
    if CANCELLED in reasons:
        return cancelled(uncertainty)
    if any(r in _SUCCESS_REASONS for r in reasons):
        return Ending(JobStatus.SUCCEEDED, "; ".join(sorted({_SUCCESS_REASONS.get(r, r) for r in reasons})),
                      uncertainty)
    return Ending(JobStatus.FAILED, "; ".join(sorted(set(reasons))), uncertainty)


def calibration_uncertainty(context: JobContext, job: CalibrationJob) -> Uncertainty:
    """From every evaluation of every run: the runs explore the same problem."""
    points = [EvaluatedPoint(index, parameters, r2, dispersion)
              for index, parameters, r2, dispersion in queue.evaluated_points(context.sessions,
                                                                                      context.job_id)]
    problem = job.problem
    if job.uncertainty["method"] == SURROGATE_POSTERIOR:
        stored = queue.load_job(context.sessions, context.job_id).evaluations
        replay = stored_evaluations(job, stored, queue.evaluation_curves(context.sessions, context.job_id))
        space = problem.feature_space()
        seen: dict[bool, list[Observation]] = {False: [], True: []}
        for row, e in zip(stored, replay, strict=True):
            seen_here = observation(space, e.x, e.r2 is None, e.curves_by_pressure, e.simulated_specimens) \
                if e.r2_lower_bound is None else None
            if seen_here is not None:
                seen[on_cheap_sample(row.optimizer_fields)].append(seen_here)
        return posterior_uncertainty(problem.lab_tests, problem.simulated_tests, problem.bounds, seen[False],
                                     points, problem.replicates, problem.lab_noise, job.settings.seed,
                                     problem.value_tests, low_fidelity_observations=seen[True],
                                     scatter_prior=problem.scatter_prior)
    return estimate_uncertainty(points, problem.bounds, problem.replicates, problem.lab_noise,
                                **{k: v for k, v in job.uncertainty.items() if k in ("method", "floor_multiple")})


def stored_evaluations(job: CalibrationJob, evaluations: list, curves: list[queue.StoredCurves]) \
        -> list[StoredEvaluation]:
    """The stored evaluations as the core replays them; with `curves` (`queue.evaluation_curves`), each one's
    simulated curves per σ3, rebuilt as the live evaluation held them."""
    names = job.problem.names
    by_key = {(c.run, c.run_index): c for c in curves}
    replay = []
    for e in evaluations:
        stored = by_key.get((e.run, e.run_index))
        curves_by_pressure = None
        if stored is not None:
            curves_by_pressure = {}
            for i, test in enumerate(job.problem.lab_tests):
                if test.confining_pressure_mpa in curves_by_pressure:
                    continue
                runs = stored.replicate_curves[i] if stored.replicate_curves else [stored.simulated_curves[i]]
                curves_by_pressure[test.confining_pressure_mpa] = [
                    TriaxialCurves.from_lists(**c) for c in runs if c is not None]
            for value_test, runs in zip(job.problem.value_tests, stored.value_test_curves or [], strict=False):
                curves_by_pressure.setdefault(value_test.confining_pressure_mpa, [
                    TriaxialCurves.from_lists(**c) for c in runs if c is not None])
        replay.append(StoredEvaluation(tuple(e.parameters[n] for n in names), e.r2, e.replicate_noise,
                                       e.r2_lower_bound, e.run_index, curves_by_pressure,
                                       _stored_specimens(stored)))
    return replay


def _stored_specimens(stored: queue.StoredCurves | None) -> dict[str, tuple[BrazilianTest, ...]]:
    """Each replicate's simulated specimen per simulation of its own, as the rows store them: the discs' strengths
    (the rows of a Brazilian test, `storage/records.py`)."""
    if stored is None:
        return {}
    return {BrazilianTest.simulation: tuple(BrazilianTest(strength) for strength in stored.tensile_strengths_mpa)}


def run_sensitivity(context: JobContext) -> Ending | str:
    """The sweep plan in order (one "run" to the storage's totals); a resumed job starts after its last point."""
    job = sensitivity_job_from_request(context.stored.request)
    queue.start_runs(context.sessions, context.job_id,
                     [{"run": 0, "seed": 0, "start": {}, **run_totals([]), "stop_reason": None}])

    def on_evaluation(record: EvaluationRecord) -> None:
        context.store(record, 0, job.lab_tests)
        log.info("sensitivity %s: point %d/%d %s R2=%s", context.job_id, record.index + 1, len(job.points),
                 record.parameters, record.r2)

    reason = sensitivity.run_sensitivity(job.lab_tests, context.make_simulator(job.sample, job.loading), job.points,
                                         on_evaluation, context.should_stop, len(context.stored.evaluations),
                                         job.objective, job.replicates)
    if reason in INTERRUPTED:
        return reason
    if reason == CANCELLED:
        return cancelled()
    return Ending(JobStatus.SUCCEEDED, f"all {len(job.points)} points evaluated")


class _Abandon(Exception):
    """The evaluation in hand was killed from outside (`reason`: SHUTDOWN or CANCELLED)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _LeaseKeeper:
    """Renews the lease from a thread while the job runs, and watches for a cancel request."""

    def __init__(self, sessions, job_id: int, worker_id: str, lease_s: float):
        self._sessions, self._job_id, self._worker_id, self._lease_s = sessions, job_id, worker_id, lease_s
        self._renew_every_s = lease_s / 3.0
        self._stop = threading.Event()
        self.lost = threading.Event()
        self.cancelled = threading.Event()
        self.on_cancel: Callable[[], None] = lambda: None
        self.in_flight: Callable[[], list[dict]] = lambda: []
        """The job's simulations running now, written with each renewal."""
        self._thread = threading.Thread(target=self._run, name=f"lease-{job_id}", daemon=True)

    @property
    def worker_id(self) -> str:
        return self._worker_id

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        renewed_at = time.monotonic()
        while not self._stop.wait(min(CANCEL_POLL_S, self._renew_every_s)):
            try:
                if not self.cancelled.is_set() and queue.cancel_requested(self._sessions, self._job_id):
                    self.cancelled.set()
                    log.info("job %s: cancel requested, killing its simulations in flight", self._job_id)
                    self.on_cancel()
                if time.monotonic() - renewed_at >= self._renew_every_s:
                    if not queue.renew_lease(self._sessions, self._job_id, self._worker_id, self._lease_s,
                                             self.in_flight()):
                        self.lost.set()
                        return
                    renewed_at = time.monotonic()
            except Exception:  # a busy database: try again at the next beat
                log.exception("lease renewal or cancel check failed")
