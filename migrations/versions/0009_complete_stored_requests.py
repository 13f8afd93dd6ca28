"""Every stored request complete: the jobs stored before a field existed get the value that reproduces how they
ran, so that the worker reads every request through one model (storage/stored_requests.py) instead of a default
at each key

Revision ID: 0009
Revises: 0008
"""
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None

# The values written here are those the worker assumed, at revision 0008, for a key a stored request lacked.
# They are spelt out rather than imported: a migration must move data the same way whatever the code becomes.
THESIS_OBJECTIVE: dict[str, Any] = {"test_weights": {"triaxial": 1.0, "ucs": 1.0, "brazilian": 0.5},
                                    "pre_peak_fraction": None}
"""The thesis's R2 over whole curves; before test weights existed, the plain mean that these weights give."""
THESIS_LOADING = {"max_axial_strain": 0.007}
"""Before the strain limit followed the lab's curves, every simulation ran to the thesis's 0.7 %."""
OPTIMIZER_BEFORE_CHOICES = {
    "method": "gsa",
    "visiting_distribution": "student_t_legacy",  # GSA's sampler before demcal sampled visits as scipy does
    "independent_runs": 1,
    "random_starts": False,
    "stop_within_noise_chains": None,
    "early_stopping": True,  # exact: the search is the same with it, so a resumed job proposes the same points
}
UNCERTAINTY_DEFAULTS = {"method": "noise likelihood", "floor_multiple": 3.0, "local_evaluations": 0}


def _complete_sample(sample: dict) -> dict:
    return {"replicates": 1, **sample}


def _complete_objective(objective: dict | None) -> dict:
    objective = objective or {}
    return {**THESIS_OBJECTIVE, **objective,
            "test_weights": {**THESIS_OBJECTIVE["test_weights"], **objective.get("test_weights", {})}}


def complete_calibration(request: dict) -> dict:
    return {
        "name": None, "fixed": {}, "lab_files": [],
        **request,
        "parameters": {name: {"start": None, **bounds} for name, bounds in request["parameters"].items()},
        "brazilian_tests": [{"platen_displacement_mm": None, "force_kn": None, **test}
                            for test in request.get("brazilian_tests", [])],
        "optimizer": {**OPTIMIZER_BEFORE_CHOICES, **request["optimizer"]},
        "objective": _complete_objective(request.get("objective")),
        "uncertainty": {**UNCERTAINTY_DEFAULTS, **request.get("uncertainty", {})},
        "sample": _complete_sample(request["sample"]),
        "loading": {**THESIS_LOADING, **request.get("loading", {})},
    }


def complete_sensitivity(request: dict) -> dict:
    return {
        "name": None, "repeat_nudge_relative": 0.0, "lab_files": [],
        **request,
        "objective": _complete_objective(request.get("objective")),
        "sample": _complete_sample(request["sample"]),
        "loading": {**THESIS_LOADING, **request.get("loading", {})},
    }


def upgrade() -> None:
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('kind', sa.String), sa.column('request', sa.JSON))
    connection = op.get_bind()
    for job_id, kind, request in connection.execute(sa.select(jobs.c.id, jobs.c.kind, jobs.c.request)).all():
        if not request:
            continue
        complete = complete_sensitivity(request) if kind == 'sensitivity' else complete_calibration(request)
        if complete != request:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(request=complete))


def downgrade() -> None:
    # Nothing to undo: the code of revision 0008 reads a complete request as it read a partial one.
    pass
