"""The ``llmdr`` command line. It only calls the public API."""

from __future__ import annotations

import typer

app = typer.Typer(help="LLM-driven deadlock detection and resolution for learned MAPF policies.", no_args_is_help=True)


def main() -> None:
    """Entry point of the ``llmdr`` script."""
    app()
