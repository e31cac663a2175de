"""SQL for trained models: versions per surgery, and the replace-by-job a re-run needs."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from .models import TrainedModel


class ModelRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def get(self, surgery_id: uuid.UUID, model_id: uuid.UUID) -> TrainedModel | None:
        return self.session.scalar(
            select(TrainedModel).where(TrainedModel.id == model_id, TrainedModel.surgery_id == surgery_id)
        )

    def latest(self, surgery_id: uuid.UUID) -> TrainedModel | None:
        return self.session.scalar(
            select(TrainedModel)
            .where(TrainedModel.surgery_id == surgery_id)
            .order_by(TrainedModel.version.desc())
            .limit(1)
        )

    def all(self, surgery_id: uuid.UUID) -> Sequence[TrainedModel]:
        return self.session.scalars(
            select(TrainedModel).where(TrainedModel.surgery_id == surgery_id).order_by(TrainedModel.version.desc())
        ).all()

    def of_job(self, job_id: uuid.UUID) -> TrainedModel | None:
        return self.session.scalar(select(TrainedModel).where(TrainedModel.job_id == job_id))

    def next_version(self, surgery_id: uuid.UUID) -> int:
        top = self.session.scalar(
            select(func.max(TrainedModel.version)).where(TrainedModel.surgery_id == surgery_id)
        )
        return (top or 0) + 1

    def add(self, model: TrainedModel) -> TrainedModel:
        self.session.add(model)
        self.session.flush()
        return model

    def delete(self, model: TrainedModel) -> set[str]:
        keys = {model.checkpoint_key}
        self.session.delete(model)
        self.session.flush()
        return keys
