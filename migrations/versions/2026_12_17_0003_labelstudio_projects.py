"""The Label Studio projects connected to the ML backend, with their connection's extra_params.

Revision ID: 0003
Revises: 0002
Created: 2026-12-17
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0003'
down_revision: str | None = '0002'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('labelstudio_projects',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('organisation_id', sa.Integer(), nullable=False),
    sa.Column('project', sa.String(length=100), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=True),
    sa.Column('seen_surgery_id', sa.Uuid(), nullable=True),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['organisation_id'], ['organisations.id'], name=op.f('fk_labelstudio_projects_organisation_id_organisations'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['seen_surgery_id'], ['surgeries.id'], name=op.f('fk_labelstudio_projects_seen_surgery_id_surgeries'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_labelstudio_projects_surgery_id_surgeries'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_labelstudio_projects')),
    sa.UniqueConstraint('organisation_id', 'project', name=op.f('uq_labelstudio_projects_organisation_id_project'))
    )
    op.create_index(op.f('ix_labelstudio_projects_organisation_id'), 'labelstudio_projects', ['organisation_id'])
    op.create_index(op.f('ix_labelstudio_projects_seen_surgery_id'), 'labelstudio_projects', ['seen_surgery_id'])
    op.create_index(op.f('ix_labelstudio_projects_surgery_id'), 'labelstudio_projects', ['surgery_id'])


def downgrade() -> None:
    op.drop_index(op.f('ix_labelstudio_projects_surgery_id'), table_name='labelstudio_projects')
    op.drop_index(op.f('ix_labelstudio_projects_seen_surgery_id'), table_name='labelstudio_projects')
    op.drop_index(op.f('ix_labelstudio_projects_organisation_id'), table_name='labelstudio_projects')
    op.drop_table('labelstudio_projects')
