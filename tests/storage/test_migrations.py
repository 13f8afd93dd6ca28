"""Migrations move existing data (a database at 0004 with GSA rows comes to head and back), and at head the
database is what storage/models.py says, on SQLite and on PostgreSQL."""

import json

import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from demcal.storage.database import _alembic_config, create_database_engine
from demcal.storage.models import Base
from demcal.worker.requests import job_from_request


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


def test_a_calibration_stored_before_scipys_sampler_keeps_its_own_to_resume(valid_request):
    stored = {**valid_request, "sample": {"preset": "tiny", "width_mm": 10.0, "height_mm": 20.0,
                                          "mean_radius_mm": 0.8, "radius_fuzz": 1 / 3, "packing_seed": 1}}
    stored["optimizer"] = {"visiting_q": 2.2, "acceptance_q": -5.0, "initial_temperature": 10.0, "max_chains": 120,
                           "seed": 1, "target_r2": 2e-4, "max_evaluations": 3}
    assert job_from_request(stored).settings.visiting_distribution == "student_t_legacy"
    assert job_from_request(stored).settings.method == "gsa"
    stored["optimizer"]["visiting_distribution"] = "tsallis"
    assert job_from_request(stored).settings.visiting_distribution == "tsallis"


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
