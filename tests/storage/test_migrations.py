"""Migrations move existing data (a database at 0004 with GSA rows comes to head and back), and at head the
database is what storage/models.py says, on SQLite and on PostgreSQL."""

import importlib.util
import json

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from demcal.objective import ObjectiveSettings
from demcal.service.schemas import CalibrationRequest, SensitivityRequest
from demcal.storage.database import (
    MIGRATIONS_DIR,
    _alembic_config,
    create_database_engine,
    create_session_factory,
    upgrade_database,
)
from demcal.storage.models import Base, Job, request_summary
from demcal.worker.requests import job_from_request, sensitivity_job_from_request

# The revision's module name starts with a digit: imported by path.
_spec = importlib.util.spec_from_file_location(
    "revision_0009", MIGRATIONS_DIR / "versions" / "0009_complete_stored_requests.py")
assert _spec and _spec.loader
_revision_0009 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_revision_0009)
complete_calibration, complete_sensitivity = _revision_0009.complete_calibration, _revision_0009.complete_sensitivity


@pytest.fixture
def database_url(tmp_path, database_backend, request):
    """Unlike conftest's copies of a session's template, this database is migrated here, from empty to head."""
    if database_backend == "postgresql":
        url = request.getfixturevalue("postgres_server").new_database_url()
    else:
        url = f"sqlite:///{tmp_path / 'demcal.db'}"
    upgrade_database(url)
    return url


def test_gsa_chain_and_temperature_move_into_the_optimizer_fields_and_back(tmp_path):
    url = f"sqlite:///{tmp_path / 'old.db'}"
    config = _alembic_config(url)
    command.upgrade(config, "0004")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        connection.execute(sa.text(
            "INSERT INTO calibrations (id, kind, status, request, max_evaluations, evaluations_done, "
            "failed_evaluations, accepted_points, best_objective, warnings, runs, uncertainty, cancel_requested, "
            "created_at) VALUES (1, 'calibration', 'running', '{}', 10, 1, 0, 1, 0.5, '[]', '[]', "
            "'{\"best_objective\": 0.5, \"floor\": 0.1}', 0, '2026-01-01')"))
        connection.execute(sa.text(
            "INSERT INTO evaluations (id, calibration_id, \"index\", run, run_index, chain, temperature, parameters, "
            "microparameters, objective, status, tests, simulated_curves, duration_s, created_at) VALUES "
            "(1, 1, 0, 0, 0, 3, 1.25, '{}', '{}', 0.5, 'succeeded', '[]', '[]', 1.0, '2026-01-01')"))
        connection.execute(sa.text(
            "INSERT INTO accepted_points (id, calibration_id, \"index\", run, evaluation_index, chain, temperature, "
            "objective, parameters, created_at) VALUES (1, 1, 0, 0, 0, 3, 1.25, 0.5, '{}', '2026-01-01')"))
    command.upgrade(config, "head")
    with engine.connect() as connection:
        # 0007: an evaluation stored before early stopping ran to its end; its CPU was not measured.
        assert connection.execute(sa.text("SELECT r2_lower_bound, cpu_seconds FROM evaluations")).one() == \
            (None, None)
        assert connection.execute(sa.text(
            "SELECT stopped_early_evaluations, simulation_cpu_seconds FROM jobs")).one() == (0, 0.0)
        # 0008: the table of every job kind is `jobs`, R2 is `r2` wherever it is stored, rows point to `job_id`.
        assert connection.execute(sa.text("SELECT job_id, r2 FROM evaluations")).one() == (1, 0.5)
        assert connection.execute(sa.text("SELECT job_id, r2 FROM accepted_points")).one() == (1, 0.5)
        best_r2, uncertainty = connection.execute(sa.text("SELECT best_r2, uncertainty FROM jobs")).one()
        assert (best_r2, json.loads(uncertainty)) == (0.5, {"best_r2": 0.5, "floor": 0.1})
        assert "calibrations" not in sa.inspect(connection).get_table_names()
        for table in ("evaluations", "accepted_points"):
            (fields,) = connection.execute(sa.text(f"SELECT optimizer_fields FROM {table}")).one()
            assert json.loads(fields) == {"chain": 3, "temperature": 1.25}
            columns = {c["name"] for c in sa.inspect(connection).get_columns(table)}
            assert "chain" not in columns and "temperature" not in columns
    command.downgrade(config, "0004")
    with engine.connect() as connection:
        assert connection.execute(sa.text("SELECT chain, temperature FROM evaluations")).one() == (3, 1.25)
        (uncertainty,) = connection.execute(sa.text("SELECT uncertainty FROM calibrations")).one()
        assert json.loads(uncertainty) == {"best_objective": 0.5, "floor": 0.1}
    engine.dispose()


def _store_at_0008(url: str, kind: str, request: dict) -> None:
    command.upgrade(_alembic_config(url), "0008")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        connection.execute(sa.text(
            "INSERT INTO jobs (id, kind, status, request, max_evaluations, evaluations_done, failed_evaluations, "
            "stopped_early_evaluations, simulation_cpu_seconds, accepted_points, warnings, runs, cancel_requested, "
            "created_at) VALUES (1, :kind, 'running', :request, 3, 0, 0, 0, 0, 0, '[]', '[]', 0, '2026-01-01')"),
            {"kind": kind, "request": json.dumps(request)})
    command.upgrade(_alembic_config(url), "head")
    engine.dispose()


def _stored_request(url: str) -> dict:
    engine = create_database_engine(url)
    with engine.connect() as connection:
        (request,) = connection.execute(sa.text("SELECT request FROM jobs")).one()
    engine.dispose()
    return json.loads(request)


def test_a_calibration_stored_before_its_fields_existed_resumes_as_it_ran(tmp_path, valid_request):
    # The request as the first revisions stored it: no Brazilian tests, objective, uncertainty, loading,
    # replicates or optimizer choices; GSA sampled its visits with demcal's own Student-t then.
    legacy = {"tests": valid_request["tests"], "parameters": {"em_gpa": {"lower": 10.0, "upper": 30.0}},
              "sample": {"preset": "tiny", "width_mm": 10.0, "height_mm": 20.0, "mean_radius_mm": 0.8,
                         "radius_fuzz": 1 / 3, "packing_seed": 1},
              "optimizer": {"visiting_q": 2.2, "acceptance_q": -5.0, "initial_temperature": 10.0, "max_chains": 120,
                            "seed": 1, "target_r2": 2e-4, "max_evaluations": 3}}
    url = f"sqlite:///{tmp_path / 'old.db'}"
    _store_at_0008(url, "calibration", legacy)
    job = job_from_request(_stored_request(url))
    assert (job.settings.method, job.settings.method_settings.visiting_distribution) == ("gsa", "student_t_legacy")
    assert job.loading.max_axial_strain == 0.007 and job.problem.replicates == 1
    assert job.problem.simulated_tests == [] and job.problem.objective == ObjectiveSettings()
    assert (job.independent_runs, job.random_starts, job.settings.early_stopping) == (1, False, True)
    assert job.problem.start == {} and job.problem.fixed == {}


def test_a_sensitivity_stored_before_nudges_existed_repeats_exactly(tmp_path, valid_request):
    legacy = {"tests": valid_request["tests"], "base": {}, "sweeps": {"em_gpa": [20.0]}, "repeats": 2,
              "sample": {"preset": "tiny", "width_mm": 10.0, "height_mm": 20.0, "mean_radius_mm": 0.8,
                         "radius_fuzz": 1 / 3, "packing_seed": 1}}
    url = f"sqlite:///{tmp_path / 'old.db'}"
    _store_at_0008(url, "sensitivity", legacy)
    job = sensitivity_job_from_request(_stored_request(url))
    assert [p.microparameters for p in job.points[-2:]] == [job.points[0].microparameters] * 2
    assert job.loading.max_axial_strain == 0.007 and job.replicates == 1


def test_completing_a_request_stored_now_changes_nothing(valid_request):
    # 0009's defaults fill only what is missing: they never overwrite what a request says.
    stored = CalibrationRequest.model_validate(valid_request).to_stored()
    assert complete_calibration(stored) == stored
    sensitivity = SensitivityRequest(tests=valid_request["tests"], sweeps={"em_gpa": [20.0]},
                                     repeat_nudge_relative=0.0, sample={"preset": "tiny"}).to_stored()
    assert complete_sensitivity(sensitivity) == sensitivity


def test_a_new_calibration_stores_scipys_sampler(client, valid_request):
    location = client.post("/calibrations", json=valid_request).headers["location"]
    optimizer = client.get(f"{location}/export").json()["request"]["optimizer"]
    assert (optimizer["method"], optimizer["visiting_distribution"]) == ("gsa", "tsallis")


def test_the_migrated_schema_is_the_models_schema(database_url):
    # What autogenerate would write for the difference between models.py and the database at head: nothing.
    engine = create_database_engine(database_url)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    engine.dispose()
    assert differences == []


def test_every_migration_goes_down_and_up_again(database_url):
    config = _alembic_config(database_url)
    command.downgrade(config, "base")
    command.upgrade(config, "head")
    engine = create_database_engine(database_url)
    with engine.connect() as connection:
        assert compare_metadata(MigrationContext.configure(connection), Base.metadata) == []
    engine.dispose()


def test_jobs_stored_before_summaries_get_theirs_and_a_new_job_writes_its_own(tmp_path, valid_request):
    """0010 fills the summary of every job from its request, as the models write it for a new job."""
    url = f"sqlite:///{tmp_path / 'old.db'}"
    stored = CalibrationRequest.model_validate({**valid_request, "name": "before 0010"}).to_stored()
    _store_at_0008(url, "calibration", stored)
    engine = create_database_engine(url)
    with engine.connect() as connection:
        (summary,) = connection.execute(sa.text("SELECT summary FROM jobs")).one()
    assert json.loads(summary) == request_summary(stored) == {
        "name": "before 0010", "sample": stored["sample"], "free_parameters": ["em_gpa", "phi_b_deg"],
        "confining_pressures_mpa": [1.0, 5.0]}
    with create_session_factory(engine).begin() as session:
        session.add(Job(request=stored, max_evaluations=1, warnings=[]))
    with engine.connect() as connection:
        assert [json.loads(s) for s in connection.execute(sa.text("SELECT summary FROM jobs")).scalars()] == \
            [request_summary(stored)] * 2
    engine.dispose()
    command.downgrade(_alembic_config(url), "0009")
    engine = create_database_engine(url)
    with engine.connect() as connection:
        assert "summary" not in {c["name"] for c in sa.inspect(connection).get_columns("jobs")}
    engine.dispose()


def before_0015(request: dict) -> dict:
    """A request as revisions before 0015 stored it: no value tests, no weights for their types."""
    request = {key: value for key, value in request.items() if key != "value_tests"}
    objective = request["objective"]
    weights = {k: v for k, v in objective["test_weights"].items() if k not in ("strength", "moduli")}
    return {**request, "objective": {**objective, "test_weights": weights}}


def _insert_job_since_0010(connection, job_id: int, kind: str, request: dict) -> None:
    """A queued job as revisions 0010 on store it (with its summary column)."""
    connection.execute(sa.text(
        "INSERT INTO jobs (id, kind, status, request, summary, max_evaluations, evaluations_done, failed_evaluations, "
        "stopped_early_evaluations, simulation_cpu_seconds, accepted_points, warnings, runs, cancel_requested, "
        "created_at) VALUES (:id, :kind, 'queued', :request, '{}', 3, 0, 0, 0, 0, 0, '[]', '[]', 0, '2026-01-01')"),
        {"id": job_id, "kind": kind, "request": json.dumps(request)})


def test_lab_files_stored_before_their_warnings_get_none_and_lose_the_key_going_down(tmp_path, valid_request):
    """0011 gives each stored lab file `warnings: []` (nothing was dropped before it); a test without εv needed no
    column: its null is a value of the request's JSON."""
    url = f"sqlite:///{tmp_path / 'old.db'}"
    lab_file = {"file": "lab_5MPa.csv", "conversions": ["σ3 = 5 MPa from the file name"], "metadata": {}}
    stored = CalibrationRequest.model_validate(valid_request).to_stored()
    before = {**before_0015(stored), "lab_files": [lab_file]}
    command.upgrade(_alembic_config(url), "0010")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        _insert_job_since_0010(connection, 1, "calibration", before)
    engine.dispose()
    command.upgrade(_alembic_config(url), "head")
    upgraded = _stored_request(url)
    assert upgraded == {**stored, "lab_files": [{**lab_file, "warnings": []}]}
    assert job_from_request(upgraded).problem.lab_tests[0].curves.has_volumetric_strain
    command.downgrade(_alembic_config(url), "0010")
    assert _stored_request(url) == before
    # A request stored now with a test of σd–εa alone is read back by the worker as such.
    del valid_request["tests"][0]["volumetric_strain"]
    alone = CalibrationRequest.model_validate(valid_request).to_stored()
    assert [t.curve_pairs for t in job_from_request(alone).problem.lab_tests] == [1, 2]


def test_sensitivity_requests_stored_before_points_get_none_and_lose_them_going_down(tmp_path, valid_request):
    """0012 gives each stored sensitivity request `points: []`; going down drops a prediction's points, and the
    calibration requests are left as they are."""
    url = f"sqlite:///{tmp_path / 'old.db'}"
    stored = SensitivityRequest.model_validate({"tests": valid_request["tests"], "repeats": 1}).to_stored()
    before = before_0015({key: value for key, value in stored.items() if key not in ("points", "peak_noise_share")})
    calibration = CalibrationRequest.model_validate(valid_request).to_stored()
    command.upgrade(_alembic_config(url), "0011")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        for job_id, kind, request in ((1, "sensitivity", before), (2, "calibration", calibration)):
            _insert_job_since_0010(connection, job_id, kind, request)
    engine.dispose()
    command.upgrade(_alembic_config(url), "head")

    def requests() -> list[dict]:
        engine = create_database_engine(url)
        with engine.connect() as connection:
            found = [json.loads(r) for r in connection.execute(sa.text("SELECT request FROM jobs ORDER BY id"))
                     .scalars()]
        engine.dispose()
        return found

    upgraded, untouched = requests()
    assert upgraded == stored and untouched == calibration
    assert len(sensitivity_job_from_request(upgraded).points) == 2  # the base point and its repeat
    command.downgrade(_alembic_config(url), "0011")
    assert requests() == [before, before_0015(calibration)]


def test_bayesian_jobs_stored_before_scatter_points_replay_without_them_and_lose_them_going_down(
        tmp_path, valid_request):
    """0013 gives each stored bayesian calibration, and each of its recorded runs, `scatter_points: 0`: it resumes
    with the rounds it started with. Other methods' jobs are left as they are."""
    url = f"sqlite:///{tmp_path / 'old.db'}"
    bayesian = CalibrationRequest.model_validate(
        {**valid_request, "optimizer": {"method": "bayesian", "max_evaluations": 12}}).to_stored()
    new_keys = ("scatter_points", "scatter_packings", *LOW_FIDELITY_KEYS)
    before = {**bayesian, "optimizer": {k: v for k, v in bayesian["optimizer"].items() if k not in new_keys}}
    run = {"run": 0, "seed": 1, "method_settings": {"batch_size": 2, "initial_points": None,
                                                    "posterior_tolerance": 0.02, "stable_rounds": 2}}
    gsa = CalibrationRequest.model_validate(valid_request).to_stored()
    command.upgrade(_alembic_config(url), "0012")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        for job_id, request in ((1, before), (2, gsa)):
            _insert_job_since_0010(connection, job_id, "calibration", request)
        connection.execute(sa.text("UPDATE jobs SET runs = :runs WHERE id = 1"), {"runs": json.dumps([run])})
    engine.dispose()

    def stored() -> list[tuple[dict, list]]:
        engine = create_database_engine(url)
        with engine.connect() as connection:
            rows = [(json.loads(r), json.loads(u)) for r, u in
                    connection.execute(sa.text("SELECT request, runs FROM jobs ORDER BY id"))]
        engine.dispose()
        return rows

    command.upgrade(_alembic_config(url), "head")
    (upgraded, runs), (untouched, _) = stored()
    assert upgraded["optimizer"]["scatter_points"] == 0 and runs[0]["method_settings"]["scatter_points"] == 0
    assert untouched == gsa
    assert job_from_request(upgraded).settings.method_settings.scatter_points == 0
    assert bayesian["optimizer"]["scatter_points"] == 2  # what a job submitted now runs with
    command.downgrade(_alembic_config(url), "0012")
    assert stored() == [(before_0015(before), [run]), (before_0015(gsa), [])]


LOW_FIDELITY_KEYS = ("low_fidelity_scale", "low_fidelity_points")
"""The bayesian settings of revision 0016."""


def test_bayesian_jobs_stored_before_a_cheap_fidelity_run_on_one_sample_and_lose_the_keys_going_down(
        tmp_path, valid_request):
    """0016 gives each stored bayesian calibration, and each of its recorded runs, `low_fidelity_scale: null`."""
    url = f"sqlite:///{tmp_path / 'old.db'}"
    bayesian = CalibrationRequest.model_validate(
        {**valid_request, "optimizer": {"method": "bayesian", "max_evaluations": 12}}).to_stored()
    before = {**bayesian, "optimizer": {k: v for k, v in bayesian["optimizer"].items() if k not in LOW_FIDELITY_KEYS}}
    run = {"run": 0, "seed": 1, "method_settings": {k: v for k, v in before["optimizer"].items()
                                                    if k in ("batch_size", "initial_points", "scatter_points")}}
    command.upgrade(_alembic_config(url), "0015")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        _insert_job_since_0010(connection, 1, "calibration", before)
        connection.execute(sa.text("UPDATE jobs SET runs = :runs WHERE id = 1"), {"runs": json.dumps([run])})
    engine.dispose()

    def stored() -> tuple[dict, list]:
        engine = create_database_engine(url)
        with engine.connect() as connection:
            request, runs = connection.execute(sa.text("SELECT request, runs FROM jobs")).one()
        engine.dispose()
        return json.loads(request), json.loads(runs)

    command.upgrade(_alembic_config(url), "head")
    upgraded, runs = stored()
    assert upgraded["optimizer"]["low_fidelity_scale"] is None and runs[0]["method_settings"]["low_fidelity_points"]
    assert job_from_request(upgraded).settings.method_settings.low_fidelity_scale is None
    command.downgrade(_alembic_config(url), "0015")
    assert stored() == (before, [run])


def test_calibrations_stored_before_value_tests_get_none_and_a_job_with_them_loses_them_going_down(
        tmp_path, valid_request):
    """0015 gives each stored calibration `value_tests: []` and every stored objective the weights of the new types;
    each evaluation gains its value tests' rows and curves. Going down, a job with value tests loses them."""
    url = f"sqlite:///{tmp_path / 'old.db'}"
    plain = CalibrationRequest.model_validate(valid_request).to_stored()
    with_values = CalibrationRequest.model_validate({**valid_request, "strength_tests": [
        {"confining_pressure_mpa": 10.0, "peak_axial_stress_mpa": 120.0}]}).to_stored()
    sensitivity = SensitivityRequest.model_validate({"tests": valid_request["tests"], "repeats": 1}).to_stored()
    command.upgrade(_alembic_config(url), "0014")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        for job_id, kind, request in ((1, "calibration", before_0015(plain)),
                                      (2, "sensitivity", before_0015(sensitivity))):
            _insert_job_since_0010(connection, job_id, kind, request)
    engine.dispose()
    command.upgrade(_alembic_config(url), "head")
    engine = create_database_engine(url)
    with engine.begin() as connection:
        _insert_job_since_0010(connection, 3, "calibration", with_values)
        found = [json.loads(r) for r in connection.execute(sa.text("SELECT request FROM jobs ORDER BY id")).scalars()]
        columns = {c["name"] for c in sa.inspect(connection).get_columns("evaluations")}
    engine.dispose()
    assert found == [plain, sensitivity, with_values] and {"value_tests", "value_test_curves"} <= columns
    assert job_from_request(found[0]).problem.value_tests == []
    assert [t.confining_pressure_mpa for t in job_from_request(found[2]).problem.value_tests] == [10.0]
    command.downgrade(_alembic_config(url), "0014")
    engine = create_database_engine(url)
    with engine.connect() as connection:
        found = [json.loads(r) for r in connection.execute(sa.text("SELECT request FROM jobs ORDER BY id")).scalars()]
        assert "value_tests" not in {c["name"] for c in sa.inspect(connection).get_columns("evaluations")}
    engine.dispose()
    assert found == [before_0015(plain), before_0015(sensitivity), before_0015(with_values)]
