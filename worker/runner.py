"""Run one claimed calibration: the core's loop, wired to storage and Yade."""

from __future__ import annotations

import logging
import threading
from typing import Callable

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from demcal.annealing import AcceptedPoint as AcceptedPointRecord
from demcal.annealing import AnnealingSettings
from demcal.calibration import (
    FAILED_EVALUATION_OBJECTIVE,
    CalibrationProblem,
    EvaluationRecord,
    ReplayDiverged,
    Simulator,
    StoredEvaluation,
    calibrate,
)
from demcal.curves import LabTest, TriaxialCurves
from demcal.presets import SampleGeometry
from storage import queue
from storage.models import AcceptedPoint, Calibration, CalibrationStatus, Evaluation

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
}


def problem_from_request(request: dict) -> tuple[CalibrationProblem, AnnealingSettings, SampleGeometry]:
    lab_tests = [
        LabTest(
            test["confining_pressure_mpa"],
            TriaxialCurves.from_lists(test["axial_strain"], test["deviatoric_stress_mpa"], test["volumetric_strain"]),
        )
        for test in request["tests"]
    ]
    parameters = request["parameters"]
    problem = CalibrationProblem(
        lab_tests=lab_tests,
        bounds={name: (b["lower"], b["upper"]) for name, b in parameters.items()},
        start={name: b["start"] for name, b in parameters.items() if b.get("start") is not None},
        fixed=request.get("fixed", {}),
    )
    optimizer = request["optimizer"]
    settings = AnnealingSettings(
        visiting_q=optimizer["visiting_q"],
        acceptance_q=optimizer["acceptance_q"],
        initial_temperature=optimizer["initial_temperature"],
        max_chains=optimizer["max_chains"],
        seed=optimizer["seed"],
        target_objective=optimizer["target_r2"],
        max_evaluations=optimizer["max_evaluations"],
    )
    sample = request["sample"]
    geometry = SampleGeometry(
        sample["width_mm"], sample["height_mm"], sample["mean_radius_mm"], sample["radius_fuzz"], sample["packing_seed"]
    )
    return problem, settings, geometry


def evaluation_row(calibration_id: int, record: EvaluationRecord) -> Evaluation:
    scores = {score.confining_pressure_mpa: score for score in record.scores}
    tests = []
    for outcome in record.outcomes:
        score = scores.get(outcome.confining_pressure_mpa)
        tests.append({
            "confining_pressure_mpa": outcome.confining_pressure_mpa,
            "r2": score.r2 if score else None,
            "r2_deviatoric_stress": score.r2_deviatoric_stress if score else None,
            "r2_volumetric_strain": score.r2_volumetric_strain if score else None,
            "status": "succeeded" if score else "failed",
            "failure_reason": outcome.failure,
            "duration_s": outcome.duration_s,
            "diagnostics": outcome.diagnostics,
            "log_tail": outcome.log_tail or None,
        })
    return Evaluation(
        calibration_id=calibration_id,
        index=record.index,
        chain=record.chain,
        temperature=record.temperature,
        parameters=record.parameters,
        microparameters=record.microparameters,
        objective=record.objective,
        status="failed" if record.failure else "succeeded",
        failure_reason=record.failure,
        tests=tests,
        simulated_curves=[o.curves.to_lists() if o.curves is not None else None for o in record.outcomes],
        duration_s=record.duration_s,
    )


def bond_warnings(record: EvaluationRecord) -> list[str]:
    warnings = []
    for outcome in record.outcomes:
        created = outcome.diagnostics.get("bonds_created")
        intact = outcome.diagnostics.get("bonds_at_loading_start")
        if created and intact is not None and intact / created < BOND_SURVIVAL_WARNING:
            warnings.append(
                f"σ3 = {outcome.confining_pressure_mpa:g} MPa: samples lose most bonds before loading "
                f"(evaluation {record.index}: {intact} of {created} intact); the fit may describe a granular "
                "packing, not a bonded rock"
            )
    return warnings


def run_calibration(
    sessions: sessionmaker[Session],
    calibration_id: int,
    worker_id: str,
    make_simulator: Callable[[SampleGeometry], Simulator],
    lease_s: float,
    shutdown: threading.Event,
) -> str:
    """Run a claimed calibration to its end; returns the status it was left in."""
    with sessions() as session:
        calibration = session.get(Calibration, calibration_id)
        request = calibration.request
        stored = session.scalars(
            select(Evaluation).where(Evaluation.calibration_id == calibration_id).order_by(Evaluation.index)
        ).all()
        replay = [StoredEvaluation(tuple(e.parameters[n] for n in request["parameters"]), e.objective) for e in stored]
        accepted_already = len(session.scalars(
            select(AcceptedPoint.id).where(AcceptedPoint.calibration_id == calibration_id)
        ).all())
    problem, settings, geometry = problem_from_request(request)
    simulator = make_simulator(geometry)
    lease = _LeaseKeeper(sessions, calibration_id, worker_id, lease_s)
    accepted_count = 0
    if replay:
        log.info("calibration %s: resuming after %d stored evaluations", calibration_id, len(replay))

    def on_evaluation(record: EvaluationRecord) -> None:
        if shutdown.is_set():
            raise _Abandon()  # its simulations were killed: not a result to keep
        queue.store_evaluation(sessions, evaluation_row(calibration_id, record))
        for warning in bond_warnings(record):
            queue.add_warning(sessions, calibration_id, warning)
        log.info("calibration %s: evaluation %d R2=%s (%.1f s)%s", calibration_id, record.index,
                 record.objective, record.duration_s, f" failed: {record.failure}" if record.failure else "")

    def on_accept(point: AcceptedPointRecord) -> None:
        nonlocal accepted_count
        accepted_count += 1
        if accepted_count <= accepted_already:
            return  # stored before the interruption; met again while replaying
        queue.store_accepted_point(sessions, AcceptedPoint(
            calibration_id=calibration_id,
            index=accepted_count - 1,
            evaluation_index=point.evaluation_index,
            chain=point.chain,
            temperature=point.temperature,
            objective=point.objective,
            parameters=dict(zip(problem.names, point.x)),
        ))

    def should_stop() -> str | None:
        if shutdown.is_set():
            return SHUTDOWN
        if lease.lost.is_set():
            return LEASE_LOST
        if queue.cancel_requested(sessions, calibration_id):
            return CANCELLED
        return None

    lease.start()
    try:
        result = calibrate(problem, simulator, settings, on_evaluation, on_accept, should_stop, replay)
    except _Abandon:
        result = None
    except ReplayDiverged as error:
        queue.finish(sessions, calibration_id, CalibrationStatus.FAILED, f"could not resume: {error}")
        return CalibrationStatus.FAILED
    except Exception as error:  # a bug or a broken environment: record it, keep the worker alive
        log.exception("calibration %s failed", calibration_id)
        queue.finish(sessions, calibration_id, CalibrationStatus.FAILED, f"{type(error).__name__}: {error}")
        return CalibrationStatus.FAILED
    finally:
        lease.stop()

    if result is None or result.stop_reason in (SHUTDOWN, LEASE_LOST):
        if result is None or result.stop_reason == SHUTDOWN:
            queue.release_lease(sessions, calibration_id, worker_id)
        return CalibrationStatus.RUNNING
    if result.stop_reason == CANCELLED:
        status, reason = CalibrationStatus.CANCELLED, "cancelled by request"
    elif result.stop_reason in _SUCCESS_REASONS:
        status, reason = CalibrationStatus.SUCCEEDED, _SUCCESS_REASONS[result.stop_reason]
        if result.best_objective >= FAILED_EVALUATION_OBJECTIVE:
            status, reason = CalibrationStatus.FAILED, f"{reason}, but no evaluation succeeded"
    else:
        status, reason = CalibrationStatus.FAILED, result.stop_reason
    queue.finish(sessions, calibration_id, status, reason)
    log.info("calibration %s %s: %s", calibration_id, status, reason)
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
