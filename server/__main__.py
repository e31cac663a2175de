"""`python -m server` is the `ssts` command."""

from .cli import main

main()
