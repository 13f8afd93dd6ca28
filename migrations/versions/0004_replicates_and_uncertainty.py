"""replicate packings per evaluation, and the uncertainty of a finished calibration

Revision ID: 0004
Revises: 0003
"""
import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Rows from before this revision ran on one packing: no dispersion, no replicate curves.
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('replicate_noise', sa.Float(), nullable=True))
        batch_op.add_column(sa.Column('replicate_curves', sa.JSON(), nullable=True))
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.add_column(sa.Column('uncertainty', sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('calibrations', schema=None) as batch_op:
        batch_op.drop_column('uncertainty')
    with op.batch_alter_table('evaluations', schema=None) as batch_op:
        batch_op.drop_column('replicate_curves')
        batch_op.drop_column('replicate_noise')
