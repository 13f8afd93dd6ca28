"""Hypothesis over the request models: any JSON a client can send is accepted or refused with a 422 that can be
sent, and what is accepted can be stored, costed and warned about without an error."""

from __future__ import annotations

import json

from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from demcal.service.errors import json_safe
from demcal.service.jobs import validated
from demcal.service.schemas import CalibrationRequest, LabTestIn, SensitivityRequest
from tests.service.test_hostile_input import GOOD_REQUEST, mutated

# What json.loads gives for any body: NaN and ±Infinity included, and strings with lone surrogates ("\ud800").
SCALARS = (st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats()
           | st.text(st.characters(codec=None, exclude_categories=()), max_size=20)
           | st.sampled_from(["\ud800", "x\udfff", "em_gpa", "tiny", "", "=1+2"]))
JSON_VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(SCALARS.filter(lambda v: isinstance(v, str)), inner, max_size=4),
                           max_leaves=12)
PATHS = st.sampled_from([
    ("name",), ("tests",), ("tests", 0), ("tests", 0, "confining_pressure_mpa"), ("tests", 0, "axial_strain"),
    ("tests", 0, "deviatoric_stress_mpa"), ("tests", 0, "volumetric_strain"), ("brazilian_tests",),
    ("parameters",), ("parameters", "em_gpa"), ("parameters", "em_gpa", "lower"), ("parameters", "em_gpa", "upper"),
    ("parameters", "em_gpa", "start"), ("fixed",), ("optimizer",), ("optimizer", "visiting_q"),
    ("optimizer", "seed"), ("objective",), ("uncertainty",), ("sample",), ("sample", "mean_radius_mm"), ("extra",),
    ("strength_tests",), ("modulus_tests",),
])


def sendable(error: RequestValidationError) -> list:
    """The 422's body as the API renders it: strict JSON (no NaN) in strict UTF-8 (no lone surrogate)."""
    response = JSONResponse(status_code=422, content={"detail": json_safe(jsonable_encoder(error.errors()))})
    detail = json.loads(response.body.decode("utf-8"))["detail"]
    assert detail and all(d["msg"] for d in detail)
    return detail


def accepted_or_named(model, payload) -> object | None:
    try:
        return validated(model, payload)
    except RequestValidationError as error:
        sendable(error)
        return None


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(PATHS, JSON_VALUES)
def test_any_value_anywhere_is_accepted_or_refused_with_a_sendable_422(path, value):
    job = accepted_or_named(CalibrationRequest, mutated(path, value))
    if job is not None:
        json.dumps(job.to_stored(), allow_nan=False)
        assert all(isinstance(w, str) for w in job.warnings())
        assert job.sphere_simulations() >= 0


def test_the_echo_of_non_finite_numbers_and_lone_surrogates_is_sendable():
    """FastAPI's own handler failed on these: `input` held NaN, and `loc` or `msg` a lone surrogate."""
    error = RequestValidationError([
        {"loc": ("body", "\ud800"), "msg": "unknown parameter '\udfff'", "type": "value_error",
         "input": {"\udc00": [float("nan"), float("inf"), -float("inf")]}},
    ])
    (detail,) = sendable(error)
    assert detail["loc"] == ["body", "\\ud800"] and detail["input"] == {"\\udc00": ["nan", "inf", "-inf"]}


FINITE = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False) | st.sampled_from([0.0, 1e-300, -1e-300,
                                                                                         5e-324, 1e300])


@st.composite
def lab_curves(draw):
    """Finite curves of any shape at any σ3, axial strain strictly increasing most of the time."""
    points = draw(st.integers(10, 40))
    axial = draw(st.lists(FINITE, min_size=points, max_size=points, unique=True))
    if draw(st.booleans()):
        axial = sorted(axial)
    return {"confining_pressure_mpa": draw(st.sampled_from([0.0, 1e-9, 1.0, 5.0, 999.0])), "axial_strain": axial,
            "deviatoric_stress_mpa": draw(st.lists(FINITE, min_size=points, max_size=points)),
            "volumetric_strain": draw(st.lists(FINITE, min_size=points, max_size=points))}


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(lab_curves(), min_size=1, max_size=3), st.lists(st.floats(1e-3, 500.0), max_size=2))
def test_any_finite_lab_curves_are_accepted_or_refused_by_name_and_accepted_ones_can_be_warned_about(tests,
                                                                                                     tensile):
    for test in tests:
        accepted_or_named(LabTestIn, test)
    request = {**GOOD_REQUEST, "tests": tests, "brazilian_tests": [{"tensile_strength_mpa": t} for t in tensile]}
    job = accepted_or_named(CalibrationRequest, request)
    if job is not None:
        json.dumps(job.to_stored(), allow_nan=False)
        json.dumps(job.warnings())
    analysis = accepted_or_named(SensitivityRequest, {"tests": tests, "repeats": 1, "sample": {"preset": "tiny"}})
    if analysis is not None:
        json.dumps(analysis.to_stored(), allow_nan=False)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(FINITE, FINITE), max_size=4),
       st.lists(st.tuples(FINITE, FINITE, FINITE | st.none(), st.tuples(FINITE, FINITE) | st.none()), max_size=3))
def test_any_finite_strengths_and_moduli_are_accepted_or_refused_by_name(strengths, moduli):
    request = {**GOOD_REQUEST, "tests": [],
               "strength_tests": [{"confining_pressure_mpa": p, "peak_axial_stress_mpa": s} for p, s in strengths],
               "modulus_tests": [{"confining_pressure_mpa": p, "youngs_modulus_gpa": e, "poissons_ratio": nu,
                                  "stress_range_mpa": None if r is None else list(r)} for p, e, nu, r in moduli]}
    job = accepted_or_named(CalibrationRequest, request)
    if job is not None:
        json.dumps(job.to_stored(), allow_nan=False)
        json.dumps(job.warnings())
        assert job.cost_estimate(2).core_hours >= 0
