"""Labellers' corrections, per frame and versioned; a surgery's automatic retraining setting;
each segmented frame's doubt (what the next frame to correct is chosen by); the retrain job kind.

Revision ID: 0006
Revises: 0005
Created: 2026-12-17
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0006'
down_revision: str | None = '0005'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('corrections',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=False),
    sa.Column('frame_index', sa.Integer(), nullable=False),
    sa.Column('version', sa.Integer(), nullable=False),
    sa.Column('source', sa.String(length=200), nullable=False),
    sa.Column('labels_key', sa.String(length=80), nullable=False),
    sa.Column('arms', sa.JSON(), nullable=False),
    sa.Column('flagged', sa.Boolean(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_corrections_surgery_id_surgeries'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_corrections')),
    sa.UniqueConstraint('surgery_id', 'frame_index', 'version', name=op.f('uq_corrections_surgery_id_frame_index_version'))
    )
    op.create_index(op.f('ix_corrections_labels_key'), 'corrections', ['labels_key'])
    op.create_index(op.f('ix_corrections_surgery_id'), 'corrections', ['surgery_id'])
    op.add_column('surgeries', sa.Column('auto_retrain_after', sa.Integer(), nullable=True))
    op.add_column('surgeries', sa.Column('corrections_pending', sa.Integer(), server_default='0', nullable=False))
    op.add_column('segmentation_masks', sa.Column('doubt', sa.JSON(), nullable=True))
    with op.batch_alter_table('jobs') as batch:
        batch.drop_constraint('kind', type_='check')
        batch.create_check_constraint('kind', "kind IN ('calibrate', 'train', 'segment', 'pipeline', 'retrain')")


def downgrade() -> None:
    op.execute("DELETE FROM jobs WHERE kind = 'retrain'")
    with op.batch_alter_table('jobs') as batch:
        batch.drop_constraint('kind', type_='check')
        batch.create_check_constraint('kind', "kind IN ('calibrate', 'train', 'segment', 'pipeline')")
    op.drop_column('segmentation_masks', 'doubt')
    op.drop_column('surgeries', 'corrections_pending')
    op.drop_column('surgeries', 'auto_retrain_after')
    op.drop_index(op.f('ix_corrections_surgery_id'), table_name='corrections')
    op.drop_index(op.f('ix_corrections_labels_key'), table_name='corrections')
    op.drop_table('corrections')
