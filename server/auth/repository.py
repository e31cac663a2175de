"""SQL for organisations and tokens."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session, joinedload

from ..surgeries.models import Surgery
from .models import ApiToken, Organisation


class AuthRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def organisation_by_name(self, name: str) -> Organisation | None:
        return self.session.scalar(select(Organisation).where(Organisation.name == name))

    def organisation_of_surgery(self, surgery_id: uuid.UUID) -> Organisation | None:
        """The organisation that owns the surgery (for a signed link, which names no organisation)."""
        return self.session.scalar(
            select(Organisation)
            .join(Surgery, Surgery.organisation_id == Organisation.id)
            .where(Surgery.id == surgery_id)
        )

    def add_organisation(self, name: str) -> Organisation:
        organisation = Organisation(name=name)
        self.session.add(organisation)
        self.session.flush()
        return organisation

    def add_token(self, token: ApiToken) -> ApiToken:
        self.session.add(token)
        self.session.flush()
        return token

    def token_by_hash(self, token_hash: str) -> ApiToken | None:
        return self.session.scalar(
            select(ApiToken).options(joinedload(ApiToken.organisation)).where(ApiToken.token_hash == token_hash)
        )

    def token(self, token_id: int) -> ApiToken | None:
        return self.session.get(ApiToken, token_id, options=[joinedload(ApiToken.organisation)])

    def tokens(self, organisation: str | None = None) -> Sequence[ApiToken]:
        query = select(ApiToken).options(joinedload(ApiToken.organisation)).order_by(ApiToken.id)
        if organisation is not None:
            query = query.join(ApiToken.organisation).where(Organisation.name == organisation)
        return self.session.scalars(query).all()
