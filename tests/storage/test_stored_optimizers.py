"""The stored optimizer, derived from the registry: requests stored before each method owned its settings read back
and replay the very search they ran; new ones store what the old ones did, and a stored model refuses what is not
its method's."""

import copy
import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from demcal.calibration import calibrate
from demcal.service.schemas import CalibrationRequest
from demcal.storage.stored_requests import LEGACY_GSA_FIELDS, StoredCalibrationRequest
from demcal.worker.requests import job_from_request
from tests.fakes import FakeSimulator

STORED_BEFORE = json.loads((Path(__file__).parent / "stored_before_method_settings.json").read_text())
"""Written by commit 4f8e968's code (its "about" says how), with what each request then ran."""


def stored(case: str) -> dict:
    """The request as migration 0015 completes it in the database (no value tests, the new types' weights)."""
    request = copy.deepcopy(STORED_BEFORE["request"])
    request["objective"]["test_weights"].update(strength=0.5, moduli=0.5)
    return {**request, "value_tests": [], "optimizer": copy.deepcopy(STORED_BEFORE["cases"][case]["optimizer"])}


@pytest.mark.parametrize("case", sorted(STORED_BEFORE["cases"]))
def test_a_request_stored_before_the_settings_were_per_method_replays_the_same_search(case):
    job = job_from_request(stored(case))
    records = []
    calibrate(job.problem, FakeSimulator(), job.run_settings(0), records.append, start=job.run_start(0))
    expected = STORED_BEFORE["cases"][case]
    assert [[r.parameters[name] for name in job.problem.names] for r in records] == expected["visits"]
    assert [r.optimizer_fields for r in records] == expected["optimizer_fields"]


def test_the_stored_gsa_settings_are_read_as_gsas_own():
    job = job_from_request(stored("gsa_student_t_legacy"))
    own = job.settings.method_settings
    assert (own.visiting_distribution, own.visiting_q, own.acceptance_q, own.initial_temperature, own.max_chains) \
        == ("student_t_legacy", 2.5, -3.0, 5.0, 120)
    assert (job.settings.seed, job.settings.max_evaluations, job.settings.target_r2) == (17, 12, 0.0)


def test_a_new_request_is_stored_as_before_less_another_methods_settings(valid_request):
    gsa = {**valid_request, "optimizer": {"max_evaluations": 12, "initial_temperature": 5, "visiting_q": 2.5,
                                          "acceptance_q": -3.0, "seed": 17, "target_r2": 0.0}}
    assert CalibrationRequest.model_validate(gsa).to_stored()["optimizer"] == stored("gsa")["optimizer"]
    tpe = {**valid_request, "optimizer": {"method": "tpe", "max_evaluations": 14, "seed": 5, "target_r2": 0.0}}
    before = {k: v for k, v in stored("tpe")["optimizer"].items() if k not in LEGACY_GSA_FIELDS}
    assert CalibrationRequest.model_validate(tpe).to_stored()["optimizer"] == before


def test_a_stored_optimizer_refuses_what_its_method_does_not_have():
    request = stored("tpe")
    request["optimizer"]["batch_size"] = 4
    with pytest.raises(ValidationError, match="batch_size"):
        StoredCalibrationRequest.model_validate(request)


def test_a_stored_gsa_optimizer_needs_every_setting_it_ran_with():
    request = stored("gsa")
    del request["optimizer"]["initial_temperature"]
    with pytest.raises(ValidationError, match="initial_temperature"):
        StoredCalibrationRequest.model_validate(request)


def test_a_job_of_a_method_this_version_does_not_know_names_it():
    request = stored("tpe")
    request["optimizer"]["method"] = "annealing2"
    with pytest.raises(ValidationError, match="'annealing2', which this version does not know"):
        StoredCalibrationRequest.model_validate(request)


def test_a_stored_request_is_not_held_to_todays_limits():
    # Stored under other limits, it still runs: the stored model checks types, not the API's ranges.
    request = stored("gsa")
    request["optimizer"]["initial_temperature"] = 100_000.0  # above today's API limit (50,000)
    assert job_from_request(request).settings.method_settings.initial_temperature == 100_000.0
