"""Calibrations gain value tests (peak strengths and elastic moduli, demcal.labtests): the stored requests gain
`value_tests` (none before) and the weights of the two new types (0.5 each, unused by jobs without such tests;
sensitivity jobs too), and each evaluation stores its value tests' scores and curves

Revision ID: 0015
Revises: 0014
"""
import sqlalchemy as sa
from alembic import op

revision = '0015'
down_revision = '0014'
branch_labels = None
depends_on = None

NEW_WEIGHTS = {"strength": 0.5, "moduli": 0.5}


def _rewrite(change) -> None:
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('kind', sa.String), sa.column('request', sa.JSON))
    connection = op.get_bind()
    # One request in memory at a time: a request holds up to 12 tests × 20,000 points.
    for job_id, kind in connection.execute(sa.select(jobs.c.id, jobs.c.kind)).all():
        request = connection.execute(sa.select(jobs.c.request).where(jobs.c.id == job_id)).scalar_one()
        if not isinstance(request, dict):
            continue
        changed = change(request, kind)
        if changed != request:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(request=changed))


def _weights(request: dict, change) -> dict:
    objective = request.get("objective")
    if not isinstance(objective, dict) or not isinstance(objective.get("test_weights"), dict):
        return request
    return {**request, "objective": {**objective, "test_weights": change(objective["test_weights"])}}


def _with_value_tests(request: dict, kind: str) -> dict:
    request = _weights(request, lambda weights: {**NEW_WEIGHTS, **weights})
    return {**request, "value_tests": request.get("value_tests", [])} if kind == 'calibration' else request


def _without_value_tests(request: dict, kind: str) -> dict:
    # Revision 0014's models forbid the keys: a job with value tests is replayed without them, the closest that
    # code can run.
    request = _weights(request, lambda weights: {k: v for k, v in weights.items() if k not in NEW_WEIGHTS})
    return {k: v for k, v in request.items() if k != "value_tests"}


def upgrade() -> None:
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('value_tests', sa.JSON(), nullable=False, server_default='[]'))
        batch_op.add_column(sa.Column('value_test_curves', sa.JSON(), nullable=True))
    _rewrite(_with_value_tests)


def downgrade() -> None:
    _rewrite(_without_value_tests)
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.drop_column('value_test_curves')
        batch_op.drop_column('value_tests')
