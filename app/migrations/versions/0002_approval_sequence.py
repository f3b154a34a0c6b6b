"""approval sequence

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15
"""
from typing import Sequence, Union

from alembic import op
import sqlalchemy as sa
import app.db


revision: str = '0002'
down_revision: Union[str, None] = '0001'
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def upgrade() -> None:
    seq = op.create_table('approval_seq',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('n', sa.Integer(), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_approval_seq'))
    )
    with op.batch_alter_table('approvals', schema=None) as batch_op:
        batch_op.add_column(sa.Column('seq', sa.Integer(), nullable=True))
        batch_op.create_unique_constraint(batch_op.f('uq_approvals_seq'), ['seq'])
    # the approvals made before this migration get their seq in id order
    conn = op.get_bind()
    ids = [r[0] for r in conn.execute(sa.text("SELECT id FROM approvals ORDER BY id"))]
    for n, approval_id in enumerate(ids, 1):
        conn.execute(sa.text("UPDATE approvals SET seq = :n WHERE id = :id"),
                     {"n": n, "id": approval_id})
    op.bulk_insert(seq, [{"id": 1, "n": len(ids)}])


def downgrade() -> None:
    with op.batch_alter_table('approvals', schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f('uq_approvals_seq'), type_='unique')
        batch_op.drop_column('seq')

    op.drop_table('approval_seq')
