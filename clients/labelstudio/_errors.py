"""The one error of the Label Studio push, and Label Studio's own error text in one line."""

from __future__ import annotations

import re
from typing import Any

import httpx

from ..errors import ClientError

# Label Studio quotes a refused prediction whole: its brush RLE, thousands of numbers, is cut out.
_LONG_NUMBER_LIST = re.compile(r"\[\s*\d+(?:\s*,\s*\d+){8,}\s*\]")


class LabelStudioError(ClientError):
    """Label Studio refused a call, could not be reached, or the project cannot show our masks."""

    def __init__(self, message: str, *, status: int | None = None, body: Any = None) -> None:
        super().__init__(" ".join(message.split()))
        self.status = status
        self.body = body


def error_text(response: httpx.Response) -> str:
    """Label Studio's error, in one line: DRF's `detail`, and its `validation_errors` when given."""
    try:
        doc = response.json()
    except ValueError:
        return " ".join(response.text.split())[:300] or response.reason_phrase
    if isinstance(doc, dict):
        parts = [str(doc["detail"])] if doc.get("detail") else []
        errors = doc.get("validation_errors")
        if errors:
            parts.append(_LONG_NUMBER_LIST.sub("[...]", str(errors))[:500])
        return "; ".join(parts) or str(doc)[:300]
    return str(doc)[:300]
