"""Names that say what they hold: the table of every job kind is `jobs` (it held sensitivity analyses and noise
floors under the name `calibrations`); an evaluation's value is `r2` wherever it is stored; rows point to their
`job_id`

Revision ID: 0008
Revises: 0007
"""
import sqlalchemy as sa
from alembic import op

revision = '0008'
down_revision = '0007'
branch_labels = None
depends_on = None

# Per row table, (old name, new name) of every renamed column; the jobs table renames its best value.
ROW_COLUMNS = {
    'evaluations': [('calibration_id', 'job_id'), ('objective', 'r2'), ('objective_lower_bound', 'r2_lower_bound')],
    'accepted_points': [('calibration_id', 'job_id'), ('objective', 'r2')],
}


def _rename_row_columns(forward: bool) -> None:
    for table, renames in ROW_COLUMNS.items():
        pairs = renames if forward else [(new, old) for old, new in renames]
        old_key, new_key = pairs[0]  # the job's id column comes first
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_index(f'ix_{table}_{old_key}')
            for old, new in pairs:
                batch_op.alter_column(old, new_column_name=new)
        # After the rename: alembic's batch builds an index from the columns the table had.
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.create_index(f'ix_{table}_{new_key}', [new_key], unique=False)


def _rename_jobs_table(old: str, new: str, old_best: str, new_best: str) -> None:
    with op.batch_alter_table(old, schema=None) as batch_op:
        batch_op.drop_constraint(f'fk_{old}_team_id_teams', type_='foreignkey')
        batch_op.drop_index(f'ix_{old}_status')
        batch_op.drop_index(f'ix_{old}_team_id')
        batch_op.alter_column(old_best, new_column_name=new_best)
    # SQLite (3.26 on) and PostgreSQL both carry the foreign keys of evaluations and accepted_points along.
    op.rename_table(old, new)
    with op.batch_alter_table(new, schema=None) as batch_op:
        batch_op.create_index(f'ix_{new}_status', ['status'], unique=False)
        batch_op.create_index(f'ix_{new}_team_id', ['team_id'], unique=False)
        batch_op.create_foreign_key(f'fk_{new}_team_id_teams', 'teams', ['team_id'], ['id'])


def _rename_uncertainty_key(old: str, new: str) -> None:
    # A finished calibration's stored interval named its best value `best_objective`.
    jobs = sa.table('jobs', sa.column('id', sa.Integer), sa.column('uncertainty', sa.JSON))
    connection = op.get_bind()
    for job_id, uncertainty in connection.execute(sa.select(jobs.c.id, jobs.c.uncertainty)).all():
        if isinstance(uncertainty, dict) and old in uncertainty:
            renamed = {(new if key == old else key): value for key, value in uncertainty.items()}
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(uncertainty=renamed))


def upgrade() -> None:
    _rename_row_columns(forward=True)
    _rename_jobs_table('calibrations', 'jobs', 'best_objective', 'best_r2')
    _rename_uncertainty_key('best_objective', 'best_r2')


def downgrade() -> None:
    _rename_uncertainty_key('best_r2', 'best_objective')
    _rename_jobs_table('jobs', 'calibrations', 'best_r2', 'best_objective')
    _rename_row_columns(forward=False)
