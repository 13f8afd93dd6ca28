"""Each job's summary: what its status and its list row show of the request (name, sample, free parameters, σ3 per
test), in a column of its own, so that a status poll and a list page no longer read the request and its lab curves

Revision ID: 0010
Revises: 0009
"""
import sqlalchemy as sa
from alembic import op

revision = '0010'
down_revision = '0009'
branch_labels = None
depends_on = None


def request_summary(request: dict) -> dict:
    """storage.models.request_summary at this revision, spelt out: a migration moves data the same way whatever
    the code becomes."""
    return {"name": request.get("name"), "sample": request.get("sample", {}),
            "free_parameters": list(request.get("parameters", {})),
            "confining_pressures_mpa": [test["confining_pressure_mpa"] for test in request.get("tests", [])]}


def upgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('summary', sa.JSON(), nullable=True))
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('request', sa.JSON),
                    sa.column('summary', sa.JSON))
    connection = op.get_bind()
    # One request in memory at a time: a request holds up to 12 tests × 20,000 points.
    for job_id in connection.execute(sa.select(jobs.c.id)).scalars().all():
        request = connection.execute(sa.select(jobs.c.request).where(jobs.c.id == job_id)).scalar_one()
        connection.execute(jobs.update().where(jobs.c.id == job_id).values(summary=request_summary(request or {})))
    # SQLite reads a row's columns in order, and a column after a large one only through that one's overflow pages
    # (megabytes of curves): rebuilt there with the curves last, a list row, a status poll and an evaluation page
    # read none of them. PostgreSQL keeps large values out of line (TOAST) whatever the order.
    sqlite = connection.dialect.name == 'sqlite'
    with op.batch_alter_table('jobs', schema=None, recreate='always' if sqlite else 'auto',
                              partial_reordering=_last(connection, 'jobs', ['request'])) as batch_op:
        batch_op.alter_column('summary', existing_type=sa.JSON(), nullable=False)
    if sqlite:
        with op.batch_alter_table('evaluations', schema=None, recreate='always', partial_reordering=_last(
                connection, 'evaluations', ['simulated_curves', 'replicate_curves'])):
            pass


def _last(connection, table: str, large: list[str]) -> list[tuple[str, ...]] | None:
    """SQLite: the table's columns in their order, `large` moved to the end (for batch_alter_table)."""
    if connection.dialect.name != 'sqlite':
        return None
    names = [c['name'] for c in sa.inspect(connection).get_columns(table) if c['name'] not in large]
    return [tuple(names + large)]


def downgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_column('summary')
