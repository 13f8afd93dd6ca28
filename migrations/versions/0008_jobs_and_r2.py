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

# (table, old name, new name) of every renamed column.
COLUMNS = [
    ('evaluations', 'calibration_id', 'job_id'),
    ('evaluations', 'objective', 'r2'),
    ('evaluations', 'objective_lower_bound', 'r2_lower_bound'),
    ('accepted_points', 'calibration_id', 'job_id'),
    ('accepted_points', 'objective', 'r2'),
    ('calibrations', 'best_objective', 'best_r2'),
]


def _rename_uncertainty_key(jobs_table: str, old: str, new: str) -> None:
    # A finished calibration's stored interval named its best value `best_objective`.
    jobs = sa.table(jobs_table, sa.column('id', sa.Integer), sa.column('uncertainty', sa.JSON))
    connection = op.get_bind()
    for job_id, uncertainty in connection.execute(sa.select(jobs.c.id, jobs.c.uncertainty)).all():
        if isinstance(uncertainty, dict) and old in uncertainty:
            renamed = {(new if key == old else key): value for key, value in uncertainty.items()}
            connection.execute(jobs.update().where(jobs.c.id == job_id).values(uncertainty=renamed))


def upgrade() -> None:
    for table in ('evaluations', 'accepted_points'):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_index(f'ix_{table}_calibration_id')
            for t, old, new in COLUMNS:
                if t == table:
                    batch_op.alter_column(old, new_column_name=new)
        # After the rename: alembic's batch builds an index from the columns the table had.
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.create_index(f'ix_{table}_job_id', ['job_id'], unique=False)
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.drop_constraint('fk_calibrations_team_id_teams', type_='foreignkey')
        batch_op.drop_index('ix_calibrations_status')
        batch_op.drop_index('ix_calibrations_team_id')
        batch_op.alter_column('best_objective', new_column_name='best_r2')
    # SQLite (3.26 on) and PostgreSQL both carry the foreign keys of evaluations and accepted_points along.
    op.rename_table('calibrations', 'jobs')
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.create_index('ix_jobs_status', ['status'], unique=False)
        batch_op.create_index('ix_jobs_team_id', ['team_id'], unique=False)
        batch_op.create_foreign_key('fk_jobs_team_id_teams', 'teams', ['team_id'], ['id'])
    _rename_uncertainty_key('jobs', 'best_objective', 'best_r2')


def downgrade() -> None:
    _rename_uncertainty_key('jobs', 'best_r2', 'best_objective')
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_constraint('fk_jobs_team_id_teams', type_='foreignkey')
        batch_op.drop_index('ix_jobs_team_id')
        batch_op.drop_index('ix_jobs_status')
        batch_op.alter_column('best_r2', new_column_name='best_objective')
    op.rename_table('jobs', 'calibrations')
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.create_index('ix_calibrations_status', ['status'], unique=False)
        batch_op.create_index('ix_calibrations_team_id', ['team_id'], unique=False)
        batch_op.create_foreign_key('fk_calibrations_team_id_teams', 'teams', ['team_id'], ['id'])
    for table in ('evaluations', 'accepted_points'):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_index(f'ix_{table}_job_id')
            for t, old, new in COLUMNS:
                if t == table:
                    batch_op.alter_column(new, new_column_name=old)
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.create_index(f'ix_{table}_calibration_id', ['calibration_id'], unique=False)
