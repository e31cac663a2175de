"""Initial schema: organisations and API tokens, surgeries and uploads, jobs, calibrations, models, segmentations.

Revision ID: 0001
Revises: (none)
Created: 2026-12-14
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = '0001'
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('organisations',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_organisations')),
    sa.UniqueConstraint('name', name=op.f('uq_organisations_name'))
    )
    op.create_table('api_tokens',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('organisation_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('prefix', sa.String(length=16), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('revoked_at', sa.DateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['organisation_id'], ['organisations.id'], name=op.f('fk_api_tokens_organisation_id_organisations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_api_tokens')),
    sa.UniqueConstraint('token_hash', name=op.f('uq_api_tokens_token_hash'))
    )
    op.create_index(op.f('ix_api_tokens_organisation_id'), 'api_tokens', ['organisation_id'])

    op.create_table('surgeries',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('organisation_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('description', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['organisation_id'], ['organisations.id'], name=op.f('fk_surgeries_organisation_id_organisations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_surgeries'))
    )
    op.create_index(op.f('ix_surgeries_organisation_id'), 'surgeries', ['organisation_id'])

    op.create_table('jobs',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=False),
    sa.Column('parent_id', sa.Uuid(), nullable=True),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('progress', sa.Float(), nullable=False),
    sa.Column('phase', sa.String(length=64), nullable=True),
    sa.Column('message', sa.Text(), nullable=True),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('error_traceback', sa.Text(), nullable=True),
    sa.Column('result', sa.JSON(), nullable=True),
    sa.Column('attempts', sa.Integer(), nullable=False),
    sa.Column('max_attempts', sa.Integer(), nullable=False),
    sa.Column('cancel_requested', sa.Boolean(), nullable=False),
    sa.Column('worker_id', sa.String(length=200), nullable=True),
    sa.Column('heartbeat_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('lease_expires_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.CheckConstraint("kind IN ('calibrate', 'train', 'segment', 'pipeline')", name=op.f('ck_jobs_kind')),
    sa.CheckConstraint("status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')", name=op.f('ck_jobs_status')),
    sa.CheckConstraint('progress >= 0 AND progress <= 1', name=op.f('ck_jobs_progress')),
    sa.ForeignKeyConstraint(['parent_id'], ['jobs.id'], name=op.f('fk_jobs_parent_id_jobs'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_jobs_surgery_id_surgeries'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_jobs'))
    )
    op.create_index(op.f('ix_jobs_parent_id'), 'jobs', ['parent_id'])
    op.create_index('ix_jobs_status_lease_expires_at', 'jobs', ['status', 'lease_expires_at'])
    op.create_index('ix_jobs_surgery_id_created_at', 'jobs', ['surgery_id', 'created_at'])

    op.create_table('uploads',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=False),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('storage_key', sa.String(length=80), nullable=False),
    sa.Column('size_bytes', sa.BigInteger(), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('filename', sa.String(length=255), nullable=True),
    sa.Column('content_type', sa.String(length=200), nullable=True),
    sa.Column('info', sa.JSON(), nullable=False),
    sa.Column('timestamps_key', sa.String(length=80), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("kind IN ('video', 'joints')", name=op.f('ck_uploads_kind')),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_uploads_surgery_id_surgeries'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_uploads')),
    sa.UniqueConstraint('surgery_id', 'kind', name=op.f('uq_uploads_surgery_id_kind'))
    )
    op.create_index(op.f('ix_uploads_storage_key'), 'uploads', ['storage_key'])
    op.create_index(op.f('ix_uploads_surgery_id'), 'uploads', ['surgery_id'])
    op.create_index(op.f('ix_uploads_timestamps_key'), 'uploads', ['timestamps_key'])

    op.create_table('calibrations',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=False),
    sa.Column('job_id', sa.Uuid(), nullable=True),
    sa.Column('version', sa.Integer(), nullable=False),
    sa.Column('T_cam_robot', sa.JSON(), nullable=False),
    sa.Column('score', sa.Float(), nullable=False),
    sa.Column('method', sa.String(length=32), nullable=False),
    sa.Column('frames', sa.JSON(), nullable=False),
    sa.Column('trace_key', sa.String(length=80), nullable=True),
    sa.Column('config', sa.JSON(), nullable=False),
    sa.Column('elapsed_s', sa.Float(), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_calibrations_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_calibrations_surgery_id_surgeries'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_calibrations')),
    sa.UniqueConstraint('job_id', name=op.f('uq_calibrations_job_id')),
    sa.UniqueConstraint('surgery_id', 'version', name=op.f('uq_calibrations_surgery_id_version'))
    )
    op.create_index(op.f('ix_calibrations_surgery_id'), 'calibrations', ['surgery_id'])
    op.create_index(op.f('ix_calibrations_trace_key'), 'calibrations', ['trace_key'])

    op.create_table('calibration_labels',
    sa.Column('calibration_id', sa.Uuid(), nullable=False),
    sa.Column('frame_index', sa.Integer(), nullable=False),
    sa.Column('storage_key', sa.String(length=80), nullable=False),
    sa.ForeignKeyConstraint(['calibration_id'], ['calibrations.id'], name=op.f('fk_calibration_labels_calibration_id_calibrations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('calibration_id', 'frame_index', name=op.f('pk_calibration_labels'))
    )
    op.create_index(op.f('ix_calibration_labels_storage_key'), 'calibration_labels', ['storage_key'])

    op.create_table('models',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=False),
    sa.Column('calibration_id', sa.Uuid(), nullable=True),
    sa.Column('job_id', sa.Uuid(), nullable=True),
    sa.Column('version', sa.Integer(), nullable=False),
    sa.Column('checkpoint_key', sa.String(length=80), nullable=False),
    sa.Column('checkpoint_bytes', sa.BigInteger(), nullable=False),
    sa.Column('config', sa.JSON(), nullable=False),
    sa.Column('metrics', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['calibration_id'], ['calibrations.id'], name=op.f('fk_models_calibration_id_calibrations'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_models_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_models_surgery_id_surgeries'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_models')),
    sa.UniqueConstraint('job_id', name=op.f('uq_models_job_id')),
    sa.UniqueConstraint('surgery_id', 'version', name=op.f('uq_models_surgery_id_version'))
    )
    op.create_index(op.f('ix_models_calibration_id'), 'models', ['calibration_id'])
    op.create_index(op.f('ix_models_checkpoint_key'), 'models', ['checkpoint_key'])
    op.create_index(op.f('ix_models_surgery_id'), 'models', ['surgery_id'])

    op.create_table('segmentations',
    sa.Column('id', sa.Uuid(), nullable=False),
    sa.Column('surgery_id', sa.Uuid(), nullable=False),
    sa.Column('model_id', sa.Uuid(), nullable=True),
    sa.Column('job_id', sa.Uuid(), nullable=True),
    sa.Column('version', sa.Integer(), nullable=False),
    sa.Column('encoding', sa.String(length=16), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('frame_count', sa.Integer(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("encoding IN ('binary', 'arms')", name=op.f('ck_segmentations_encoding')),
    sa.ForeignKeyConstraint(['job_id'], ['jobs.id'], name=op.f('fk_segmentations_job_id_jobs'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['model_id'], ['models.id'], name=op.f('fk_segmentations_model_id_models'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['surgery_id'], ['surgeries.id'], name=op.f('fk_segmentations_surgery_id_surgeries'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_segmentations')),
    sa.UniqueConstraint('job_id', name=op.f('uq_segmentations_job_id')),
    sa.UniqueConstraint('surgery_id', 'version', name=op.f('uq_segmentations_surgery_id_version'))
    )
    op.create_index(op.f('ix_segmentations_model_id'), 'segmentations', ['model_id'])
    op.create_index(op.f('ix_segmentations_surgery_id'), 'segmentations', ['surgery_id'])

    op.create_table('segmentation_masks',
    sa.Column('segmentation_id', sa.Uuid(), nullable=False),
    sa.Column('frame_index', sa.Integer(), nullable=False),
    sa.Column('storage_key', sa.String(length=80), nullable=False),
    sa.Column('score', sa.Float(), nullable=True),
    sa.ForeignKeyConstraint(['segmentation_id'], ['segmentations.id'], name=op.f('fk_segmentation_masks_segmentation_id_segmentations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('segmentation_id', 'frame_index', name=op.f('pk_segmentation_masks'))
    )
    op.create_index(op.f('ix_segmentation_masks_storage_key'), 'segmentation_masks', ['storage_key'])


def downgrade() -> None:
    op.drop_table('segmentation_masks')
    op.drop_table('segmentations')
    op.drop_table('models')
    op.drop_table('calibration_labels')
    op.drop_table('calibrations')
    op.drop_table('uploads')
    op.drop_table('jobs')
    op.drop_table('surgeries')
    op.drop_table('api_tokens')
    op.drop_table('organisations')
