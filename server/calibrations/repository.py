"""SQL for calibrations: versions per surgery with their label rows (server/db/versioned.py)."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.orm import selectinload

from ..db.base import Base
from ..db.versioned import VersionedResults
from .errors import CalibrationNotFound
from .models import Calibration, CalibrationLabel


class CalibrationRepository(VersionedResults[Calibration]):
    model = Calibration
    noun = "calibration"
    not_found = CalibrationNotFound
    eager = (selectinload(Calibration.labels),)

    def add_with_labels(self, calibration: Calibration, labels: dict[int, str]) -> Calibration:
        """The calibration and the stored label PNG of each frame (0-based index -> storage key)."""
        rows = [CalibrationLabel(frame_index=index, storage_key=key) for index, key in sorted(labels.items())]
        return self.add(calibration, rows)

    def attach(self, result: Calibration, child: Base) -> None:
        assert isinstance(child, CalibrationLabel)
        child.calibration_id = result.id

    def children(self, result: Calibration) -> Sequence[Base]:
        return list(result.labels)

    def storage_keys(self, result: Calibration) -> set[str]:
        keys = {label.storage_key for label in result.labels}
        keys.update(k for k in (result.trace_key, result.overview_key) if k)
        return keys
