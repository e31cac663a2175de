"""The SQL of the ML backend's projects."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from .models import LabelStudioProject


class LabelStudioProjectRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def get(self, organisation_id: int, project: str) -> LabelStudioProject | None:
        return self.session.scalars(
            select(LabelStudioProject).where(
                LabelStudioProject.organisation_id == organisation_id, LabelStudioProject.project == project
            )
        ).one_or_none()

    def get_or_add(self, organisation_id: int, project: str) -> LabelStudioProject:
        found = self.get(organisation_id, project)
        if found is None:
            found = LabelStudioProject(organisation_id=organisation_id, project=project, params={})
            self.session.add(found)
            self.session.flush()
        return found
