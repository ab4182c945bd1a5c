"""``llmdr train``: imitation training of the local policy (needs ``pip install 'llmdr[train]'``)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from llmdr import ui
from llmdr.ui import make_console

console = make_console()


def train(
    out: Annotated[Path, typer.Option(help="output folder: checkpoint.pt, data/, history.json, model.onnx, best.onnx")] = Path("runs/train"),
    seed: Annotated[int, typer.Option(help="seed of instances, mixing, sampling and initial weights")] = 0,
    rounds: Annotated[int, typer.Option(help="rounds including round 0 (behaviour cloning of PIBT)")] = 8,
    episodes: Annotated[int, typer.Option(help="episodes rolled out per round")] = 100,
    epochs: Annotated[int, typer.Option(help="passes over the aggregated data per round")] = 2,
    time_budget: Annotated[float, typer.Option(help="seconds this invocation may run")] = 2700.0,
    batch_size: Annotated[int, typer.Option(help="samples per gradient step")] = 512,
    lr: Annotated[float, typer.Option(help="Adam learning rate")] = 2e-3,
    beta_decay: Annotated[float, typer.Option(help="round k executes the expert with probability beta_decay**k")] = 0.5,
    threads: Annotated[int, typer.Option(help="torch threads for fitting (rollouts use one onnxruntime thread)")] = 1,
    arch: Annotated[str, typer.Option(help="local (llmdr's ONNX policy) | dhc | dcc (team networks, saved as .pth)")] = "local",
    expert: Annotated[str, typer.Option(help="pibt (one PIBT step) | lacam (the next step of a LaCAM* plan; arch local)")] = "pibt",
    width: Annotated[int | None, typer.Option(help="conv channels (local 32, dhc 128)")] = None,
    hidden: Annotated[int | None, typer.Option(help="hidden units (local 128, dhc/dcc 256)")] = None,
    chunk: Annotated[int, typer.Option(help="dhc/dcc: steps unrolled per gradient step")] = 8,
    val_per_setting: Annotated[int, typer.Option(help="validation instances per setting (5 settings)")] = 4,
    resume: Annotated[bool, typer.Option(help="continue after the last finished round in --out")] = False,
    quick: Annotated[bool, typer.Option(help="a seconds-long smoke run on tiny maps")] = False,
    card: Annotated[Path | None, typer.Option(help="also write a model card (markdown) here")] = None,
    progress: Annotated[bool, typer.Option(help="show progress bars")] = True,
) -> None:
    """Train a policy by imitating PIBT or LaCAM (behaviour cloning, then DAgger): llmdr's local ONNX policy, or DHC / DCC."""
    try:
        from llmdr.learned.training import TrainConfig, Trainer, quick_config
    except ImportError as exc:
        ui.error(console, f"training needs torch and onnx: pip install 'llmdr[train]' ({exc})")
        raise typer.Exit(2) from None
    from llmdr.learned.card import model_card

    try:
        net: dict[str, Any] = dict(arch=arch, width=width, hidden=hidden, chunk=chunk)
        config = quick_config(seed=seed, time_budget=time_budget, **net) if quick else TrainConfig(
            seed=seed, rounds=rounds, episodes=episodes, epochs=epochs, time_budget=time_budget, batch_size=batch_size,
            lr=lr, beta_decay=beta_decay, threads=threads, val_per_setting=val_per_setting, expert=expert, **net,
        )
    except ValueError as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    command = "llmdr train " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    trainer = Trainer(config, out, progress=progress, log=console.print)
    trainer.extra_metadata = {"llmdr.train.command": command}
    try:
        history = trainer.run(resume=resume)
    except ValueError as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    text = model_card(config, history, command)
    (out / "MODEL_CARD.md").write_text(text)
    if card is not None:
        card.write_text(text)
    best = out / ("best.onnx" if config.arch == "local" else "best.pth")
    console.print(f"best model: {best}; model card: {out / 'MODEL_CARD.md'}")
