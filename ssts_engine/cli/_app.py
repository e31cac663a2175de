"""The Typer application, its console and the entry point that turns input errors into one line."""

from __future__ import annotations

import sys

import typer
from rich.console import Console

from ..errors import SstsError

app = typer.Typer(
    add_completion=False, no_args_is_help=True,
    help="SSTS: tool segmentation of surgical video from the robot's kinematics, without manual labels.",
)
console = Console(stderr=True)


def main() -> None:
    try:
        app(standalone_mode=False)
    except SstsError as exc:
        console.print(f"[red]error:[/red] {exc}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except (typer.Exit, typer.Abort) as exc:
        sys.exit(getattr(exc, "exit_code", 1))
    except typer.TyperException as exc:
        # Usage errors (missing option, bad value) arrive here with standalone_mode=False;
        # Typer carries its own click, so they are TyperException, not click.ClickException.
        console.print(f"[red]error:[/red] {exc.format_message()}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
