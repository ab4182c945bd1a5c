"""``llmdr validate``: check a whole trajectory file written by ``llmdr run --out``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from llmdr import LlmdrError, ui, validate_trajectory_file
from llmdr.ui import make_console

console = make_console()


def validate(path: Annotated[Path, typer.Argument(help="trajectory JSON written by llmdr run --out")]) -> None:
    """Check a whole trajectory file: its format, fields and types, legal moves, no vertex or swap
    conflicts, success and steps, the step limit, and every metric of its result block."""
    try:
        doc = validate_trajectory_file(path)
    except (LlmdrError, ValueError, OSError, RecursionError, json.JSONDecodeError) as exc:
        console.print(ui.labelled("invalid:", "red", f"{exc}"), soft_wrap=True)
        raise typer.Exit(1) from None
    result = doc["result"]
    console.print(ui.labelled("valid:", "green", f"{len(doc['paths'])} agents, {doc['steps']} steps, "
                              f"success={doc['success']}, ISR={result['isr']:.3f}"), soft_wrap=True)
