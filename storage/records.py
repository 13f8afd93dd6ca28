"""The stored form of the core's results: an evaluation's row from its record, a run's totals from its rows."""

from __future__ import annotations

from demcal.calibration import EvaluationRecord, SimulationOutcome
from demcal.curves import LabTest, mean_curves
from demcal.labtests import BrazilianScore, BrazilianTest
from demcal.statuses import EvaluationStatus
from demcal.storage.models import Evaluation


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
    discs = [o for o in record.outcomes if o.simulation == BrazilianTest.simulation]
    scores = [score for test, score in zip(record.simulated_tests, record.simulated_scores, strict=True)
              if isinstance(test, BrazilianTest)]
    return [{
        "lab_tensile_strength_mpa": score.lab_tensile_strength_mpa if score else None,
        "simulated_tensile_strength_mpa": score.simulated_tensile_strength_mpa if score else None,
        "r2": score.r2 if score else None,
        **_runs_summary(discs, score is not None),
        "replicates": [{"replicate": o.replicate,
                        "tensile_strength_mpa": o.curves.tensile_strength_mpa
                        if isinstance(o.curves, BrazilianTest) else None,
                        "curve": o.curves.curve_lists() if isinstance(o.curves, BrazilianTest) else None,
                        "failure_reason": o.failure, "duration_s": o.duration_s, "diagnostics": o.diagnostics}
                       for o in discs],
    } for score in scores if score is None or isinstance(score, BrazilianScore)]


def value_test_rows(record: EvaluationRecord) -> tuple[list[dict], list[list]]:
    """Per value test: its score and its σ3's runs' summary; and each replicate's curves at its σ3."""
    rows, curves = [], []
    for test, score in zip(record.value_tests, record.value_scores, strict=True):
        runs = [o for o in record.outcomes
                if o.simulation is None and o.confining_pressure_mpa == test.confining_pressure_mpa]
        rows.append({**test.to_dict(), "simulated": score.simulated if score else None,
                     "r2": score.r2 if score else None, "replicate_r2": list(score.replicate_r2) if score else [],
                     **_runs_summary(runs, score is not None)})
        curves.append([o.triaxial.to_lists() if o.curves is not None else None for o in runs])
    return rows, curves


def evaluation_row(job_id: int, run: int, record: EvaluationRecord, lab_tests: list[LabTest]) -> Evaluation:
    """Per lab test: its scores, and the diagnostics of every replicate simulation of its σ3."""
    tests, scored_curves, replicate_curves = [], [], []
    for test, score in zip(lab_tests, record.scores, strict=True):
        runs = [o for o in record.outcomes
                if o.simulation is None and o.confining_pressure_mpa == test.confining_pressure_mpa]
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
    value_rows, value_curves = value_test_rows(record)
    return Evaluation(
        job_id=job_id,
        run=run,
        run_index=record.index,
        optimizer_fields=record.optimizer_fields,
        parameters=record.parameters,
        microparameters=record.microparameters,
        r2=record.r2,
        r2_lower_bound=record.r2_lower_bound,
        cpu_seconds=record.cpu_seconds,
        replicate_noise=record.replicate_noise,
        status=EvaluationStatus.FAILED if record.failure else
        EvaluationStatus.STOPPED_EARLY if record.stopped_early else EvaluationStatus.SUCCEEDED,
        failure_reason=record.failure,
        tests=tests,
        brazilian_tests=brazilian_rows(record),
        value_tests=value_rows,
        value_test_curves=value_curves or None,
        simulated_curves=scored_curves,
        replicate_curves=replicate_curves if record.replicates > 1 else None,
        duration_s=record.duration_s,
    )


def run_totals(evaluations: list[Evaluation]) -> dict:
    """A run's running totals from its stored evaluations (none for a new run)."""
    scored = [(e, e.r2) for e in evaluations if e.r2 is not None]
    best = min(scored, key=lambda pair: pair[1])[0] if scored else None
    return {
        "evaluations_done": len(evaluations),
        "failed_evaluations": sum(e.status == EvaluationStatus.FAILED for e in evaluations),
        "stopped_early_evaluations": sum(e.status == EvaluationStatus.STOPPED_EARLY for e in evaluations),
        "best_r2": best.r2 if best else None,
        "best_parameters": best.parameters if best else None,
        "best_evaluation_index": best.index if best else None,
    }
