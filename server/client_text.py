"""Text a client sends must be storable as given: no NUL character, no lone UTF-16 surrogate, no
JSON nested past `MAX_JSON_DEPTH`.

PostgreSQL refuses both characters in text (and a lone surrogate cannot be encoded to UTF-8 at
all), while SQLite takes them: refusing them where they come in makes the two back ends answer
alike, with a 422 that names the field, instead of a 500 from the database. JSON's `\\u0000`
and `\\ud800` escapes are the way in: raw bytes are not valid UTF-8, which the parser refuses.
`refuse_unstorable_json` checks every JSON body that FastAPI parses (an app-wide dependency);
routes that read their own body call `unstorable_text`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from fastapi import Request
from fastapi.routing import APIRoute
from starlette.concurrency import run_in_threadpool

from .errors import validation_problem

# Deeper than any document of the API (a Label Studio task with its predictions is about 7 deep);
# Python's own parser and serializer fail with RecursionError near 1000.
MAX_JSON_DEPTH = 64
_UNSTORABLE = re.compile("[\x00\ud800-\udfff]")
# Bodies up to this size are checked in the event loop; larger ones in a thread.
_INLINE_BYTES = 256 * 1024

Location = tuple[str | int, ...]


def unstorable_text(doc: Any, max_depth: int = MAX_JSON_DEPTH) -> tuple[Location, str] | None:
    """The location of the first string (key or value) of `doc` that cannot be stored, and why; None
    when every one can. A document nested deeper than `max_depth` is refused at the first such level."""
    stack: list[tuple[Any, Location]] = [(doc, ())]
    while stack:
        value, location = stack.pop()
        if isinstance(value, str):
            if (found := _UNSTORABLE.search(value)) is not None:
                return location, _why(found.group())
        elif isinstance(value, dict | list):
            if len(location) >= max_depth:
                return location, f"nested deeper than {max_depth} levels; send a flatter document"
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for key, item in items:
                if isinstance(key, str) and (found := _UNSTORABLE.search(key)) is not None:
                    return (*location, key), f"its name {_why(found.group())}"
                stack.append((item, (*location, key)))
    return None


def _why(char: str) -> str:
    if char == "\x00":
        return "holds a NUL character (\\u0000), which cannot be stored; remove it"
    return (
        f"holds a lone UTF-16 surrogate (\\u{ord(char):04x}), which is not a character and cannot be stored; "
        "send the text as valid Unicode"
    )


async def refuse_unstorable_json(request: Request) -> None:
    """An app-wide dependency: a route's JSON body (parsed by FastAPI before any dependency runs) with a
    string that cannot be stored is refused as `422 /problems/invalid-request` naming the field."""
    route = request.scope.get("route")
    if not isinstance(route, APIRoute) or route.body_field is None or not _is_json(request):
        return
    body = await request.body()  # read and kept by FastAPI already
    if not body:
        return
    try:
        doc = await request.json()  # parsed and kept by FastAPI already
    except (ValueError, RecursionError):
        return  # FastAPI answers it
    found = unstorable_text(doc) if len(body) <= _INLINE_BYTES else await run_in_threadpool(unstorable_text, doc)
    if found is not None:
        location, why = found
        raise validation_problem([{"loc": ("body", *location), "msg": why, "type": "string_unstorable"}])


def _is_json(request: Request) -> bool:
    media_type = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    return media_type == "application/json" or (media_type.startswith("application/") and media_type.endswith("+json"))


def json_path(location: Sequence[str | int]) -> str:
    """('robot', 'arms', 0, 'name') -> 'robot.arms[0].name' (the paths of the surgery format's errors)."""
    out = ""
    for part in location:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + part
    return out or "$"
