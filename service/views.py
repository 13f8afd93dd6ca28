"""ORM rows to response bodies."""

from __future__ import annotations

import statistics
from typing import Sequence

from demcal.curves import LabTest, TriaxialCurves, compression_test_type
from demcal.labtests import value_test_from_dict
from demcal.labtests.strength import PEAK
from demcal.macro import MacroProperties, macro_properties, relative_difference
from demcal.parameters import complete_microparameters
from demcal.scatter_prior import scatter_prior_for
from demcal.sensitivity import determinism, first_given_point
from demcal.service.schemas import (
    AcceptedPointOut,
    BestBrazilianOut,
    BestOut,
    BestTestOut,
    BrazilianCurveOut,
    BrazilianResultOut,
    CurvesOut,
    EvaluationOut,
    JobSummary,
    MacroComparisonOut,
    ParameterStatistics,
    PredictedTestOut,
    PredictionOut,
    ResolutionOut,
    SampleIn,
    SensitivityOut,
    SensitivityRowOut,
    TestResultOut,
    ValueTestResultOut,
)
from demcal.statuses import EvaluationStatus
from demcal.storage.models import AcceptedPoint, Evaluation, Job, utcnow
from demcal.storage.stored_requests import StoredSample


def summary(calibration: Job) -> JobSummary:
    """The job's status and progress, from its own columns: its request (the lab curves) is not read."""
    request = calibration.summary
    elapsed_s = rate_per_hour = time_left_s = None
    if calibration.started_at is not None:
        elapsed_s = ((calibration.finished_at or utcnow()) - calibration.started_at).total_seconds()
        if calibration.evaluations_done and elapsed_s > 0:
            rate_per_hour = calibration.evaluations_done / elapsed_s * 3600.0
            if calibration.finished_at is None:
                left = max(calibration.max_evaluations - calibration.evaluations_done, 0)
                time_left_s = left / rate_per_hour * 3600.0
    if calibration.finished_at is not None:
        time_left_s = 0.0
    return JobSummary(
        id=calibration.id,
        kind=calibration.kind,
        name=request["name"],
        status=calibration.status,
        status_reason=calibration.status_reason,
        warnings=calibration.warnings,
        sample=request["sample"],
        free_parameters=request["free_parameters"],
        confining_pressures_mpa=request["confining_pressures_mpa"],
        evaluations_done=calibration.evaluations_done,
        failed_evaluations=calibration.failed_evaluations,
        stopped_early_evaluations=calibration.stopped_early_evaluations,
        simulation_cpu_seconds=calibration.simulation_cpu_seconds,
        max_evaluations=calibration.max_evaluations,
        best_r2=calibration.best_r2,
        best_parameters=calibration.best_parameters,
        best_evaluation_index=calibration.best_evaluation_index,
        created_at=calibration.created_at,
        started_at=calibration.started_at,
        finished_at=calibration.finished_at,
        elapsed_s=elapsed_s,
        evaluations_per_hour=rate_per_hour,
        estimated_time_left_s=time_left_s,
        runs=calibration.runs,
        parameter_statistics=parameter_statistics(calibration.runs),
        uncertainty=calibration.uncertainty,
        simulations_in_flight=calibration.simulations_in_flight or [],
    )


def parameter_statistics(runs: list[dict]) -> dict[str, ParameterStatistics]:
    bests = [run["best_parameters"] for run in runs if run["best_parameters"]]
    if not bests:
        return {}
    return {
        name: ParameterStatistics(
            mean=statistics.fmean(b[name] for b in bests),
            std=statistics.stdev([b[name] for b in bests]) if len(bests) > 1 else 0.0,
            runs=len(bests),
        )
        for name in bests[0]
    }


def evaluation(row: Evaluation) -> EvaluationOut:
    return EvaluationOut(
        index=row.index,
        run=row.run,
        run_index=row.run_index,
        optimizer_fields=row.optimizer_fields,
        parameters=row.parameters,
        microparameters=row.microparameters,
        r2=row.r2,
        r2_lower_bound=row.r2_lower_bound,
        replicate_noise=row.replicate_noise,
        status=row.status,
        failure_reason=row.failure_reason,
        duration_s=row.duration_s,
        cpu_seconds=row.cpu_seconds,
        created_at=row.created_at,
        tests=[TestResultOut(**test, test_type=compression_test_type(test["confining_pressure_mpa"]))
               for test in row.tests],
        brazilian_tests=[BrazilianResultOut(**test) for test in row.brazilian_tests],
        value_tests=value_test_results(row.value_tests),
    )


def value_test_results(rows: list[dict]) -> list[ValueTestResultOut]:
    results = []
    for row in rows:
        test = value_test_from_dict(row)
        results.append(ValueTestResultOut(
            test_type=row["test_type"], confining_pressure_mpa=test.confining_pressure_mpa, lab_test=test.to_dict(),
            lab_values=test.lab_values(), simulated_values=row["simulated"], r2=row["r2"], status=row["status"],
            failure_reason=row["failure_reason"], duration_s=row["duration_s"], diagnostics=row["diagnostics"]))
    return results


def accepted_point(row: AcceptedPoint) -> AcceptedPointOut:
    return AcceptedPointOut(
        index=row.index,
        run=row.run,
        evaluation_index=row.evaluation_index,
        optimizer_fields=row.optimizer_fields,
        r2=row.r2,
        parameters=row.parameters,
    )


def macro_comparison(experimental: list[LabTest], simulated: list[LabTest], lab_tensile_mpa: Sequence[float] = (),
                     model_tensile_mpa: Sequence[float] = (),
                     value_tests: Sequence[ValueTestResultOut] = ()) -> MacroComparisonOut:
    """The lab's macro properties against the model's; the peak strengths among the value tests join the
    envelope on both sides (the model's peak at their σ3, null where it failed)."""
    strengths = [t for t in value_tests if t.test_type == "strength"]
    lab = macro_properties(experimental, lab_tensile_mpa, [(t.confining_pressure_mpa, t.lab_values[PEAK])
                                                           for t in strengths])
    model = macro_properties(simulated, model_tensile_mpa, [
        (t.confining_pressure_mpa, (t.simulated_values or {}).get(PEAK)) for t in strengths])

    def envelope(properties: MacroProperties, field: str) -> float | None:
        return getattr(properties.mohr_coulomb, field) if properties.mohr_coulomb else None

    differences = {
        "youngs_modulus": relative_difference(model.youngs_modulus_gpa, lab.youngs_modulus_gpa),
        "poissons_ratio": relative_difference(model.poissons_ratio, lab.poissons_ratio),
        "friction_angle": relative_difference(envelope(model, "friction_angle_deg"),
                                              envelope(lab, "friction_angle_deg")),
        "ucs": relative_difference(envelope(model, "ucs_mpa"), envelope(lab, "ucs_mpa")),
    }
    # "ucs" is the envelope's intercept C0; "ucs_test" the unconfined tests' own peak.
    for key, name in (("ucs_test", "ucs_mpa"), ("tensile_strength", "tensile_strength_mpa"),
                      ("ucs_to_tensile_ratio", "ucs_to_tensile_ratio")):
        if getattr(lab, name) is not None:
            differences[key] = relative_difference(getattr(model, name), getattr(lab, name))
    for lab_test, model_test in zip(lab.tests, model.tests, strict=True):
        differences[f"peak_deviatoric_stress_{lab_test.confining_pressure_mpa:g}mpa"] = relative_difference(
            model_test.peak_deviatoric_stress_mpa, lab_test.peak_deviatoric_stress_mpa
        )
    return MacroComparisonOut(experimental=lab.to_dict(), simulated=model.to_dict(), relative_difference=differences)


def best(calibration: Job, row: Evaluation) -> BestOut:
    tests = []
    replicate_curves = row.replicate_curves or [[] for _ in row.tests]
    for lab_test, result, simulated, replicates in zip(calibration.request["tests"], row.tests, row.simulated_curves,
                                                        replicate_curves, strict=True):
        tests.append(
            BestTestOut(
                test_type=compression_test_type(lab_test["confining_pressure_mpa"]),
                confining_pressure_mpa=lab_test["confining_pressure_mpa"],
                r2=result["r2"],
                experimental=CurvesOut(
                    axial_strain=lab_test["axial_strain"],
                    deviatoric_stress_mpa=lab_test["deviatoric_stress_mpa"],
                    volumetric_strain=lab_test.get("volumetric_strain"),
                ),
                simulated=CurvesOut(**simulated),
                replicates=[CurvesOut(**curves) for curves in replicates if curves is not None],
                diagnostics=result["diagnostics"],
            )
        )
    experimental = [LabTest(t.confining_pressure_mpa, TriaxialCurves.from_lists(**t.experimental.model_dump()))
                    for t in tests]
    simulated = [LabTest(t.confining_pressure_mpa, TriaxialCurves.from_lists(**t.simulated.model_dump()))
                 for t in tests]
    brazilian = [
        BestBrazilianOut(
            lab_tensile_strength_mpa=result["lab_tensile_strength_mpa"],
            simulated_tensile_strength_mpa=result["simulated_tensile_strength_mpa"],
            r2=result["r2"],
            experimental=BrazilianCurveOut(platen_displacement_mm=lab_test["platen_displacement_mm"],
                                           force_kn=lab_test["force_kn"])
            if lab_test.get("platen_displacement_mm") is not None else None,
            replicates=[BrazilianCurveOut(**replicate["curve"]) for replicate in result["replicates"]
                        if replicate["curve"] is not None],
            diagnostics=result["diagnostics"],
        )
        for lab_test, result in zip(calibration.request["brazilian_tests"], row.brazilian_tests, strict=True)
    ]
    values = value_test_results(row.value_tests)
    return BestOut(
        calibration_id=calibration.id,
        evaluation_index=row.index,
        r2=row.r2,
        parameters=row.parameters,
        microparameters=row.microparameters,
        tests=tests,
        brazilian_tests=brazilian,
        value_tests=values,
        macro_properties=macro_comparison(experimental, simulated,
                                          [t.lab_tensile_strength_mpa for t in brazilian],
                                          [t.simulated_tensile_strength_mpa for t in brazilian], values),
        resolution=resolution(calibration.request["sample"]),
        uncertainty=calibration.uncertainty,
    )


def resolution(sample: dict) -> ResolutionOut:
    """The stored sample (`SampleIn.resolved()`) as the resolution an answer holds for."""
    geometry = SampleIn.from_resolved(StoredSample.model_validate(sample)).geometry()
    spheres = geometry.estimated_spheres()
    name = f"the {sample['preset']} preset's " if sample.get("preset") else "a "
    return ResolutionOut(
        preset=sample.get("preset"), width_mm=geometry.width_mm, height_mm=geometry.height_mm,
        mean_radius_mm=geometry.mean_radius_mm, estimated_spheres=spheres, replicates=sample["replicates"],
        statement=f"these microparameters hold for {name}{geometry.width_mm:g} × {geometry.height_mm:g} mm prism of "
                  f"about {spheres} spheres (mean radius {geometry.mean_radius_mm:g} mm); at another size the same "
                  "microparameters give another strength (docs/scale.md)")


def sensitivity(job: Job, evaluations: list[Evaluation]) -> SensitivityOut:
    """Evaluations that varied nothing are the base point and its repeats; the sweeps' are table rows; those from
    the first point on (after the sweeps and the repeats, as `demcal.sensitivity.plan` orders them) make the
    prediction."""
    request = job.request
    base = complete_microparameters({}, request["base"])
    first_point = first_given_point(request["sweeps"], request["repeats"])
    planned = [e for e in evaluations if e.index < first_point]
    base_runs = [e for e in planned if not e.parameters]
    rows = [
        SensitivityRowOut(
            parameter=name, value=value, r2=e.r2, r2_per_test=[t["r2"] for t in e.tests],
            status=e.status, failure_reason=e.failure_reason,
        )
        for e in planned for name, value in e.parameters.items()
    ]
    return SensitivityOut(
        job=summary(job),
        base_microparameters=base,
        base_r2=base_runs[0].r2 if base_runs else None,
        table=rows,
        determinism=determinism([e.r2 for e in base_runs], request["repeat_nudge_relative"]),
        prediction=prediction(request, [e for e in evaluations if e.index >= first_point])
        if request.get("points") else None,
    )


def peak_noise_share(request: dict, confining_pressure_mpa: float) -> float | None:
    """A lab specimen's noise about the draws' peak σd at σ3, as a share of it: where the sample's packing scatter
    is measured (`demcal.scatter_prior`), the measure at that σ3 times √(1 + 1/M), M the sample's packings (the
    draws' shared bias); else the calibration's own share over the σ3 it fitted (`peak_noise_share`)."""
    sample = StoredSample.model_validate(request["sample"])
    prior = scatter_prior_for(sample.geometry())
    measured = prior.variance(f"σ3 = {confining_pressure_mpa:g} MPa: peak_deviatoric_stress_mpa", 1.0) \
        if prior is not None else None
    if measured is None:
        return request.get("peak_noise_share")
    return ((1 + 1 / sample.replicates) * measured[0]) ** 0.5


def prediction(request: dict, evaluations: list[Evaluation]) -> PredictionOut:
    """Each unseen lab test's peak against the peaks simulated at the points (the mean curve of a point's
    replicates), and each point's R2 of it."""
    succeeded = [e for e in evaluations if e.status == EvaluationStatus.SUCCEEDED and e.simulated_curves]
    tests = []
    for i, test in enumerate(request["tests"]):
        peaks = [max(e.simulated_curves[i]["deviatoric_stress_mpa"]) for e in succeeded
                 if e.simulated_curves[i] is not None]
        lab_peak = max(test["deviatoric_stress_mpa"])
        mean = statistics.mean(peaks) if peaks else None
        sd = statistics.stdev(peaks) if len(peaks) > 1 else None
        band, share = None, peak_noise_share(request, test["confining_pressure_mpa"])
        if mean is not None and sd is not None and share is not None:
            half = 1.96 * (sd**2 + (share * mean) ** 2) ** 0.5
            band = [mean - half, mean + half]
        tests.append(PredictedTestOut(
            confining_pressure_mpa=test["confining_pressure_mpa"], lab_peak_deviatoric_stress_mpa=lab_peak,
            simulated_peaks_mpa=peaks, mean_mpa=mean, sd_mpa=sd,
            lab_within_range=min(peaks) <= lab_peak <= max(peaks) if len(peaks) > 1 else None,
            band_mpa=band, lab_within_band=None if band is None else band[0] <= lab_peak <= band[1],
            r2=[e.tests[i]["r2"] for e in evaluations],
        ))
    return PredictionOut(draws=len(request["points"]), done=len(evaluations),
                         failed=sum(e.status == EvaluationStatus.FAILED for e in evaluations), tests=tests)
