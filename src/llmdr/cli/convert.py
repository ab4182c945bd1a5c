"""``llmdr convert primal``: PRIMAL's TensorFlow 1 checkpoint -> a torch state dict (``pip install 'llmdr[tf]'``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from llmdr import ui
from llmdr.errors import PolicyError
from llmdr.ui import make_console

HELP = "Convert published checkpoints to the torch layouts llmdr loads strictly."

console = make_console()


def primal(
    source: Annotated[Path, typer.Argument(help="the TF checkpoint prefix (.../model-123) or its folder")],
    out: Annotated[Path, typer.Option(help="the torch state dict to write (load it with --policy primal:OUT)")] = Path("primal.pth"),
    scope: Annotated[str, typer.Option(help="the network's variable scope in the checkpoint")] = "global/qvalues/",
) -> None:
    """Read PRIMAL's TF1 checkpoint (needs TensorFlow) and write its weights in llmdr's PRIMAL layout."""
    try:
        from llmdr.learned.primal import convert_tf_checkpoint
    except ImportError as exc:
        ui.error(console, f"converting needs torch: pip install 'llmdr[torch]' ({exc})")
        raise typer.Exit(2) from exc
    try:
        path = convert_tf_checkpoint(source, out, scope if scope.endswith("/") else scope + "/")
    except PolicyError as exc:
        ui.error(console, str(exc))
        raise typer.Exit(1) from exc
    ui.note(console, f"wrote {path} (--policy primal:{path})")
