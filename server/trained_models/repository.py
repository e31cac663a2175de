"""SQL for trained models: versions per surgery (server/db/versioned.py)."""

from __future__ import annotations

from ..db.versioned import VersionedResults
from .models import TrainedModel


class ModelRepository(VersionedResults[TrainedModel]):
    model = TrainedModel

    def storage_keys(self, result: TrainedModel) -> set[str]:
        return {result.checkpoint_key}
