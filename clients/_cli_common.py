"""What every command of `ssts-client` shares: the settings of the root options, the consoles,
the common options and arguments, and the rendering of results (text or `--json`)."""

from __future__ import annotations

import datetime as dt
import json
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from .client import Client
from .errors import ClientError

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)


class UsageError(ClientError):
    """A bad argument or local file: exit status 2."""


@dataclass
class Settings:
    """The root options (`--url`, `--token`), which every command's client is made from."""

    url: str
    token: str | None

    def client(self) -> Client:
        return Client(self.url, self.token)


AsJson = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON on stdout.")]
SurgeryId = Annotated[str, typer.Argument(help="The surgery's id.", show_default=False)]
OutPath = Annotated[Path, typer.Option("--out", "-o", help="File to write (atomically).", show_default=False)]
LsUrlOpt = Annotated[
    str, typer.Option("--ls-url", envvar="LABEL_STUDIO_URL", help="Label Studio's address.", show_default=False)
]
LsTokenOpt = Annotated[
    str,
    typer.Option(
        "--ls-token", envvar="LABEL_STUDIO_API_KEY",
        help="Label Studio API token: a Personal Access Token (exchanged for access tokens) or a legacy token.",
        show_default=False,
    ),
]
CvatUrlOpt = Annotated[str, typer.Option("--cvat-url", envvar="CVAT_URL", help="CVAT's address.", show_default=False)]
CvatTaskOpt = Annotated[int, typer.Option("--task", help="The CVAT task's id.", show_default=False)]
CvatTokenOpt = Annotated[
    str | None,
    typer.Option("--cvat-token", envvar="CVAT_ACCESS_TOKEN", help="A CVAT personal access token.", show_default=False),
]
CvatUserOpt = Annotated[str | None, typer.Option("--cvat-user", envvar="CVAT_USER", help="Or a CVAT user...")]
CvatPasswordOpt = Annotated[
    str | None, typer.Option("--cvat-password", envvar="CVAT_PASSWORD", help="...and password.", show_default=False)
]


def root_settings(ctx: typer.Context) -> Settings:
    settings = ctx.find_object(Settings)
    assert settings is not None
    return settings


def print_json(doc: Any) -> None:
    sys.stdout.write(json.dumps(doc, indent=2, default=str) + "\n")


def when(t: dt.datetime | None) -> str | None:
    return f"{t:%Y-%m-%d %H:%M}" if t is not None else None


def table(columns: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    table = Table()
    for name in columns:
        # Ids are what one copies: whole, on one line, however narrow the terminal.
        table.add_column(name, no_wrap=name == "id", min_width=36 if name == "id" else None)
    for row in rows:
        table.add_row(*("-" if v is None else str(v) for v in row))
    # Piped output has no width to fit: do not squeeze the table into 80 columns.
    (out if out.is_terminal else Console(highlight=False, width=200)).print(table)


def render(as_json: bool, doc: Any, human: Callable[[], None]) -> None:
    if as_json:
        print_json(doc)
    else:
        human()


def report_file(as_json: bool, path: Path, **extra: Any) -> None:
    size = path.stat().st_size
    render(
        as_json,
        {"path": str(path), "bytes": size, **extra},
        lambda: err.print(f"wrote {path} ({size} bytes)"),
    )


