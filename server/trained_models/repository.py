"""SQL for trained models: versions per surgery (server/db/versioned.py)."""

from __future__ import annotations

from ..db.versioned import VersionedResults
from .errors import ModelNotFound
from .models import TrainedModel


class ModelRepository(VersionedResults[TrainedModel]):
    model = TrainedModel
    noun = "model"
    not_found = ModelNotFound

    def storage_keys(self, result: TrainedModel) -> set[str]:
        return {result.checkpoint_key}
