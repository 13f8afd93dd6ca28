"""The bayesian method gains a cheap fidelity (`low_fidelity_scale`, `low_fidelity_points`): the bayesian jobs stored
before ran on one sample and keep doing so (low_fidelity_scale null), so that they resume by replay exactly

Revision ID: 0016
Revises: 0015
"""
import sqlalchemy as sa
from alembic import op

revision = '0016'
down_revision = '0015'
branch_labels = None
depends_on = None

BEFORE = {"low_fidelity_scale": None, "low_fidelity_points": 24}
KEYS = tuple(BEFORE)


def _rewrite(change) -> None:
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('kind', sa.String), sa.column('request', sa.JSON),
                    sa.column('runs', sa.JSON))
    connection = op.get_bind()
    # One request in memory at a time: a request holds up to 12 tests × 20,000 points.
    for job_id in connection.execute(sa.select(jobs.c.id).where(jobs.c.kind == 'calibration')).scalars().all():
        request, runs = connection.execute(sa.select(jobs.c.request, jobs.c.runs).where(jobs.c.id == job_id)).one()
        optimizer = (request or {}).get("optimizer") or {}
        if optimizer.get("method") != "bayesian":
            continue
        new_request = {**request, "optimizer": change(optimizer)}
        new_runs = [{**run, "method_settings": change(run["method_settings"])} if run.get("method_settings")
                    else run for run in (runs or [])]
        if new_request != request or new_runs != runs:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(request=new_request, runs=new_runs))


def upgrade() -> None:
    _rewrite(lambda settings: {**BEFORE, **settings})


def downgrade() -> None:
    # Revision 0015's models forbid the keys. A job that ran a cheap fidelity cannot be replayed by that code
    # (its first points ran on another sample); it keeps its stored evaluations, and resumes as a one-fidelity job.
    _rewrite(lambda settings: {key: value for key, value in settings.items() if key not in KEYS})
