"""``llmdr pogema export``: the POGEMA benchmark's MAPF instances as llmdr instance sets.

Needs the ``pogema`` extra (the instances come from pogema-toolbox's map generators and
POGEMA's start/target generator); the sets written need nothing to run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from llmdr import ui
from llmdr.ui import make_console

console = make_console()
HELP = "The POGEMA integration: export the POGEMA benchmark's MAPF instances."
DEFAULT_OUT = Path("pogema-sets")
SET_KINDS = ("random", "mazes", "warehouse")


def _ints(text: str | None, what: str) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise typer.BadParameter(f"{what}: expected comma-separated integers, got {text!r}") from None


def export(
    out: Annotated[Path, typer.Option(help="folder for the set files (read by the pogema bench config)")] = DEFAULT_OUT,
    sets: Annotated[str, typer.Option(help="comma-separated: random, mazes, warehouse")] = "warehouse",
    agents: Annotated[str | None, typer.Option(help="comma-separated team sizes (default: the benchmark's for each set)")] = None,
    limit: Annotated[int | None, typer.Option(min=1, help="first N instances of each set (default: all 128)")] = None,
) -> None:
    """Write pogema_{set}_{n}agents.json for each set and team size (128 instances each, 128 steps)."""
    kinds = [k.strip() for k in sets.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in SET_KINDS]
    if unknown or not kinds:
        raise typer.BadParameter(f"--sets: unknown {unknown or sets!r}; known: {', '.join(SET_KINDS)}")
    sizes = _ints(agents, "--agents")
    try:
        from llmdr.integrations import pogema as integration

        for kind in kinds:
            for n in sizes or integration.BENCHMARK_AGENTS[kind]:
                path = integration.export_set(kind, n, out, limit)
                console.print(f"wrote {path}")
    except ImportError as exc:
        ui.error(console, exc)
        raise typer.Exit(2) from None
    except (ValueError, OSError) as exc:
        ui.error(console, exc)
        raise typer.Exit(2) from None
