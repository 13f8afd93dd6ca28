"""Downloads for reports: plots (PNG, SVG), CSV tables, the whole calibration as JSON."""

from __future__ import annotations

import csv
import io
from typing import Literal

from fastapi import APIRouter, HTTPException, Response, status
from fastapi.concurrency import run_in_threadpool

from demcal.labtests import ValueTest, value_test_from_dict
from demcal.optimizer import on_cheap_sample
from demcal.parameters import MICROPARAMETERS
from demcal.service import jobs, plots, views
from demcal.service.deps import SessionDep, TeamDep, rate_limit
from demcal.service.routes.calibrations import CalibrationId
from demcal.storage import jobs as stored_jobs

router = APIRouter(prefix="/calibrations", tags=["downloads"])
ImageFormat = Literal["png", "svg"]


FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")
"""What makes a spreadsheet read a cell as a formula (OWASP, "CSV injection")."""


def neutralised(cell):
    """A text cell that a spreadsheet would run as a formula, prefixed with ' so that it is shown as text; numbers,
    negative ones and text that reads as one ("-1.5e-3") included, stay numbers."""
    if not isinstance(cell, str) or not cell.startswith(FORMULA_PREFIXES):
        return cell
    try:
        float(cell)
    except ValueError:
        return "'" + cell
    return cell


def _csv(filename: str, header: list[str], rows: list[list]) -> Response:
    """Every CSV download: formulas neutralised in the header and the rows."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow([neutralised(cell) for cell in header])
    writer.writerows([neutralised(cell) for cell in row] for row in rows)
    return Response(buffer.getvalue(), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/{calibration_id}/plots/r2.{image_format}", summary="R2 and best R2 against evaluation number",
            response_class=Response, responses={200: {"content": {"image/png": {}, "image/svg+xml": {}}}},
            dependencies=[rate_limit("plots")])
async def plot_r2(calibration_id: CalibrationId, image_format: ImageFormat, session: SessionDep, team: TeamDep):
    calibration = jobs.get_calibration(session, team, calibration_id)
    # A two-fidelity search's cheap evaluations score the cheap sample, not the calibration's: not in its history.
    history = [(e.index, e.r2) for e in stored_jobs.evaluations(session, calibration_id)
               if not on_cheap_sample(e.optimizer_fields)]
    image = await run_in_threadpool(plots.r2_history, history, f"calibration {calibration.id}: R2 history",
                                    image_format)
    return Response(image, media_type=plots.MEDIA_TYPES[image_format])


@router.get("/{calibration_id}/plots/curves.{image_format}", summary="Lab against best simulated curves",
            response_class=Response, responses={200: {"content": {"image/png": {}, "image/svg+xml": {}}}},
            dependencies=[rate_limit("plots")])
async def plot_curves(calibration_id: CalibrationId, image_format: ImageFormat, session: SessionDep, team: TeamDep):
    calibration = jobs.get_calibration(session, team, calibration_id)
    best = views.best(calibration, jobs.best_evaluation(session, calibration))
    title = f"calibration {calibration.id}: best R2 = {best.r2:.3g} (evaluation {best.evaluation_index})"
    image = await run_in_threadpool(plots.curve_comparison, [t.model_dump() for t in best.tests], title, image_format,
                                    [t.model_dump() for t in best.brazilian_tests],
                                    [t.model_dump() for t in best.value_tests])
    return Response(image, media_type=plots.MEDIA_TYPES[image_format])


@router.get("/{calibration_id}/plots/pairs.{image_format}",
            summary="Evaluated points pair by pair, coloured by R2, with the set indistinguishable from the best",
            response_class=Response, responses={200: {"content": {"image/png": {}, "image/svg+xml": {}}}},
            dependencies=[rate_limit("plots")])
async def plot_pairs(calibration_id: CalibrationId, image_format: ImageFormat, session: SessionDep, team: TeamDep):
    calibration = jobs.get_calibration(session, team, calibration_id)
    names = list(calibration.request["parameters"])
    evaluations = [e for e in stored_jobs.evaluations(session, calibration_id) if e.r2 is not None]
    position = {e.index: i for i, e in enumerate(evaluations)}
    marked = (calibration.uncertainty or {}).get("indistinguishable", [])
    best = calibration.best_evaluation_index
    image = await run_in_threadpool(
        plots.parameter_pairs, [(e.parameters, e.r2) for e in evaluations if e.r2 is not None], names,
        {n: MICROPARAMETERS[n].unit for n in names}, [position[i] for i in marked if i in position],
        None if best is None else position.get(best), f"calibration {calibration.id}: evaluated points",
        image_format)
    return Response(image, media_type=plots.MEDIA_TYPES[image_format])


@router.get("/{calibration_id}/intervals.csv", summary="The interval per free parameter, as CSV",
            response_class=Response)
def intervals_csv(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> Response:
    calibration = jobs.get_calibration(session, team, calibration_id)
    uncertainty = calibration.uncertainty or {}
    rows = [[name, i["best"], i["lower"], i["upper"], i["share_of_bounds"], uncertainty["method"],
             uncertainty["floor_multiple"], uncertainty["expected_floor"], uncertainty["threshold"]]
            for name, i in uncertainty.get("intervals", {}).items()]
    return _csv(f"calibration-{calibration_id}-intervals.csv",
                ["parameter", "best", "lower", "upper", "share_of_bounds", "method", "floor_multiple",
                 "expected_floor_r2", "threshold_r2"], rows)


@router.get("/{calibration_id}/posterior.csv", summary="The surrogate posterior's samples, as CSV",
            response_class=Response)
def posterior_csv(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> Response:
    """Up to 400 equally weighted posterior samples of the free parameters (uncertainty.method "surrogate
    posterior"); 404 while there is none."""
    calibration = jobs.get_calibration(session, team, calibration_id)
    posterior = (calibration.uncertainty or {}).get("posterior")
    if not posterior:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "this calibration has no posterior (yet): it is given by "
                            "uncertainty.method \"surrogate posterior\" once the calibration has finished")
    return _csv(f"calibration-{calibration_id}-posterior.csv", posterior["parameters"], posterior["samples"])


@router.get("/{calibration_id}/evaluations.csv", summary="Every evaluation as CSV", response_class=Response)
def evaluations_csv(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> Response:
    calibration = jobs.get_calibration(session, team, calibration_id)
    names = list(calibration.request["parameters"])
    evaluations = stored_jobs.evaluations(session, calibration_id)
    fields = optimizer_field_names(e.optimizer_fields for e in evaluations)
    value_tests = [value_test_from_dict(t) for t in calibration.request.get("value_tests", [])]
    rows = []
    for e in evaluations:
        per_test = [t["r2"] for t in e.tests] + [t["r2"] for t in e.brazilian_tests]
        if e.brazilian_tests:
            per_test.append(e.brazilian_tests[0]["simulated_tensile_strength_mpa"])
        for test, row in zip(value_tests, e.value_tests, strict=True):
            per_test += [row["r2"], *((row["simulated"] or {}).get(name) for name in test.lab_values())]
        rows.append([e.index, e.run, e.run_index, *(e.optimizer_fields.get(f) for f in fields),
                     *(e.parameters[n] for n in names),
                     e.r2, e.r2_lower_bound, e.replicate_noise, *per_test, e.status,
                     e.failure_reason or "", round(e.duration_s, 3), e.cpu_seconds])
    return _csv(f"calibration-{calibration_id}-evaluations.csv",
                ["index", "run", "run_index", *fields, *names, "r2", "r2_lower_bound", "replicate_noise_r2",
                 *test_columns(calibration.request["tests"], len(calibration.request["brazilian_tests"])),
                 *value_test_columns(value_tests),
                 "status", "failure_reason", "duration_s", "cpu_seconds"], rows)


def test_columns(tests: list[dict], brazilian_tests: int = 0) -> list[str]:
    """r2_sigma3_5mpa per test (r2_ucs at σ3 = 0); several specimens at one σ3 are told apart by their order.
    With Brazilian tests, r2_brazilian_specimenN each and the simulated tensile strength."""
    pressures = [t["confining_pressure_mpa"] for t in tests]
    brazilian = [f"r2_brazilian_specimen{i + 1}" for i in range(brazilian_tests)]
    return _compression_columns(pressures) + (brazilian + ["dem_tensile_strength_mpa"] if brazilian else [])


def value_test_columns(value_tests: list[ValueTest]) -> list[str]:
    """Per value test: r2_strength_sigma3_10mpa (r2_moduli_…), then each simulated value, dem_youngs_modulus_gpa_…;
    several of one type at one σ3 are told apart by their order."""
    names: list[str] = []
    keys = [(t.test_type.value, t.confining_pressure_mpa) for t in value_tests]
    for i, (test, key) in enumerate(zip(value_tests, keys, strict=True)):
        suffix = f"sigma3_{test.confining_pressure_mpa:g}mpa"
        if keys.count(key) > 1:
            suffix += f"_specimen{keys[:i].count(key) + 1}"
        names += [f"r2_{test.test_type.value}_{suffix}", *(f"dem_{name}_{suffix}" for name in test.lab_values())]
    return names


def _compression_columns(pressures: list[float]) -> list[str]:
    names = []
    for i, pressure in enumerate(pressures):
        name = "r2_ucs" if pressure == 0 else f"r2_sigma3_{pressure:g}mpa"
        if pressures.count(pressure) > 1:
            name += f"_specimen{pressures[:i].count(pressure) + 1}"
        names.append(name)
    return names


@router.get("/{calibration_id}/accepted.csv", summary="Accepted points as CSV", response_class=Response)
def accepted_csv(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> Response:
    calibration = jobs.get_calibration(session, team, calibration_id)
    names = list(calibration.request["parameters"])
    points = stored_jobs.accepted_points(session, calibration_id)
    fields = optimizer_field_names(p.optimizer_fields for p in points)
    rows = [[p.index, p.run, p.evaluation_index, *(p.optimizer_fields.get(f) for f in fields),
             *(p.parameters[n] for n in names), p.r2] for p in points]
    return _csv(f"calibration-{calibration_id}-accepted.csv",
                ["index", "run", "evaluation_index", *fields, *names, "r2"], rows)


def optimizer_field_names(all_fields) -> list[str]:
    """The optimizer's own columns (GSA: chain, temperature), in the order first met."""
    return list(dict.fromkeys(name for fields in all_fields for name in fields))


@router.get("/{calibration_id}/best/curves.csv", summary="Lab and best simulated curves as CSV",
            response_class=Response)
def best_curves_csv(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> Response:
    calibration = jobs.get_calibration(session, team, calibration_id)
    best = views.best(calibration, jobs.best_evaluation(session, calibration))
    rows = []
    for test in best.tests:
        for source, curves in (("lab", test.experimental), ("dem", test.simulated)):
            # A lab test of σd–εa alone: its volumetric_strain cells are empty.
            volumetric: list[float | None] = [*curves.volumetric_strain] if curves.volumetric_strain is not None \
                else [None] * len(curves.axial_strain)
            rows += [[test.confining_pressure_mpa, source, a, s, v] for a, s, v in
                     zip(curves.axial_strain, curves.deviatoric_stress_mpa, volumetric, strict=True)]
    return _csv(f"calibration-{calibration_id}-best-curves.csv",
                ["confining_pressure_mpa", "source", "axial_strain", "deviatoric_stress_mpa", "volumetric_strain"],
                rows)


@router.get("/{calibration_id}/export", summary="The whole calibration as one JSON document")
def export(calibration_id: CalibrationId, session: SessionDep, team: TeamDep) -> dict:
    calibration = jobs.get_calibration(session, team, calibration_id)
    best = (views.best(calibration, jobs.best_evaluation(session, calibration)).model_dump(mode="json")
            if calibration.best_evaluation_index is not None else None)
    return {
        "calibration": views.summary(calibration).model_dump(mode="json"),
        "request": calibration.request,
        "evaluations": [views.evaluation(e).model_dump(mode="json")
                        for e in stored_jobs.evaluations(session, calibration_id)],
        "accepted": [views.accepted_point(p).model_dump(mode="json")
                     for p in stored_jobs.accepted_points(session, calibration_id)],
        "best": best,
    }
