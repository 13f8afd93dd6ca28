"""Each stored lab file's warnings: what the reader dropped from its data (a post-peak snap-back, an artefact at the
curve's start) or found garbled; the lab files stored before the reader dropped anything get none

No column changes: a lab test's volumetric_strain, now null for a test of σd–εa alone, is a key of the `request`
JSON, and every request stored before holds a list there, which the models still read.

Revision ID: 0011
Revises: 0010
"""
import sqlalchemy as sa
from alembic import op

revision = '0011'
down_revision = '0010'
branch_labels = None
depends_on = None


def with_lab_file_warnings(request: dict) -> dict:
    """The request with `warnings` in each of its lab files: [] where it had none (nothing was dropped then)."""
    return {**request, "lab_files": [{"warnings": [], **lab_file} for lab_file in request.get("lab_files", [])]}


def without_lab_file_warnings(request: dict) -> dict:
    return {**request, "lab_files": [{key: value for key, value in lab_file.items() if key != "warnings"}
                                     for lab_file in request.get("lab_files", [])]}


def _rewrite(change) -> None:
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('request', sa.JSON))
    connection = op.get_bind()
    # One request in memory at a time: a request holds up to 12 tests × 20,000 points.
    for job_id in connection.execute(sa.select(jobs.c.id)).scalars().all():
        request = connection.execute(sa.select(jobs.c.request).where(jobs.c.id == job_id)).scalar_one()
        if not request or not request.get("lab_files"):
            continue
        changed = change(request)
        if changed != request:
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(request=changed))


def upgrade() -> None:
    _rewrite(with_lab_file_warnings)


def downgrade() -> None:
    # Revision 0010's models forbid the key. A request with a test of σd–εa alone (volumetric_strain null) stays
    # as it is: that code cannot run it either way.
    _rewrite(without_lab_file_warnings)
