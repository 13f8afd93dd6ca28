"""the optimizer's own fields as JSON: GSA's chain and temperature are no longer columns every method must fill

Revision ID: 0005
Revises: 0004
"""
import json

import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None

TABLES = ('evaluations', 'accepted_points')


def upgrade() -> None:
    connection = op.get_bind()
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(sa.Column('optimizer_fields', sa.JSON(), nullable=False, server_default='{}'))
        rows = connection.execute(sa.text(f"SELECT id, chain, temperature FROM {table}")).all()
        for row_id, chain, temperature in rows:
            connection.execute(sa.text(f"UPDATE {table} SET optimizer_fields = :fields WHERE id = :id"),
                               {"fields": json.dumps({"chain": chain, "temperature": temperature}), "id": row_id})
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_column('chain')
            batch_op.drop_column('temperature')


def downgrade() -> None:
    connection = op.get_bind()
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(sa.Column('chain', sa.Integer(), nullable=False, server_default='0'))
            batch_op.add_column(sa.Column('temperature', sa.Float(), nullable=False, server_default='0'))
        rows = connection.execute(sa.text(f"SELECT id, optimizer_fields FROM {table}")).all()
        for row_id, fields in rows:
            fields = json.loads(fields) if isinstance(fields, str) else fields
            connection.execute(sa.text(f"UPDATE {table} SET chain = :chain, temperature = :temperature WHERE id = :id"),
                               {"chain": fields.get("chain", 0), "temperature": fields.get("temperature", 0.0),
                                "id": row_id})
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_column('optimizer_fields')
