"""Segmentations keep their masks' export encodings (COCO, Label Studio, CVAT RLEs) as one stored file.

Revision ID: 0002
Revises: 0001
Created: 2026-12-14
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0002'
down_revision: str | None = '0001'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column('segmentations', sa.Column('encodings_key', sa.String(length=80), nullable=True))
    op.create_index(op.f('ix_segmentations_encodings_key'), 'segmentations', ['encodings_key'])


def downgrade() -> None:
    op.drop_index(op.f('ix_segmentations_encodings_key'), table_name='segmentations')
    op.drop_column('segmentations', 'encodings_key')
