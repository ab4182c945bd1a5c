"""``llmdr train``: imitation training of the local policy or a team architecture (needs ``pip install 'llmdr[train]'``)."""

from __future__ import annotations

import shlex
import shutil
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
    temperature: Annotated[float, typer.Option(help="local policy: sampling temperature of rollouts and validation, "
                                                    "recorded in the model as the one to run it with (0: argmax)")] = 1.0,
    arch: Annotated[str, typer.Option(help="local (llmdr's ONNX policy) | dhc | dcc | primal | sacha | eph (team networks: "
                                           ".pth per round, best.onnx at the end)")] = "local",
    expert: Annotated[str, typer.Option(help="pibt (one PIBT step, ties in Action order) | pibt-free (equally short moves into free cells first) | pibt-random (ties drawn at random; pibt-random:Q: with probability Q) | lacam (the next step of a LaCAM* plan)")] = "pibt",
    width: Annotated[int | None, typer.Option(help="conv channels (local 32, dhc/sacha 128)")] = None,
    hidden: Annotated[int | None, typer.Option(help="hidden units (local 128, dhc/dcc/eph/sacha 256, primal 512)")] = None,
    chunk: Annotated[int, typer.Option(help="team networks: steps unrolled per gradient step")] = 8,
    team_batches: Annotated[int, typer.Option(help="team networks: gradient steps per epoch, random chunks (0: every chunk once)")] = 0,
    precision: Annotated[str, typer.Option(help="team networks: weights of the shipped ONNX model: float32 | float16 | int8")] = "float16",
    ship: Annotated[bool, typer.Option(help="team networks: install the model and its card as llmdr's own weights (llmdr/data/ARCH.onnx)")] = False,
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
        net: dict[str, Any] = dict(arch=arch, width=width, hidden=hidden, chunk=chunk, team_batches=team_batches)
        config = quick_config(seed=seed, time_budget=time_budget, expert=expert, **net) if quick else TrainConfig(
            seed=seed, rounds=rounds, episodes=episodes, epochs=epochs, time_budget=time_budget, batch_size=batch_size,
            lr=lr, beta_decay=beta_decay, threads=threads, val_per_setting=val_per_setting, expert=expert,
            temperature=temperature, **net,
        )
    except ValueError as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    if precision not in ("float32", "float16", "int8"):
        ui.error(console, f"--precision must be float32, float16 or int8, got {precision!r}")
        raise typer.Exit(2)
    if ship and config.arch == "local":
        ui.error(console, "--ship installs a team network's weights; the local policy ships as llmdr_local.onnx (copy best.onnx there)")
        raise typer.Exit(2)
    command = "llmdr train " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    trainer = Trainer(config, out, progress=progress, log=console.print)
    trainer.extra_metadata = {"llmdr.train.command": command}
    try:
        history = trainer.run(resume=resume)
    except ValueError as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    export = _export_team(config, out, precision, trainer.extra_metadata) if config.arch != "local" and history else None
    text = model_card(config, history, command, export.lines() if export else None)
    (out / "MODEL_CARD.md").write_text(text)
    if card is not None:
        card.write_text(text)
    best = export.model if export else out / ("best.onnx" if config.arch == "local" else "best.pth")
    console.print(f"best model: {best}; model card: {out / 'MODEL_CARD.md'}")
    if export and ship:
        from llmdr.learned.team_onnx import shipped_team_path

        target = shipped_team_path(config.arch)
        shutil.copyfile(export.model, target)
        target.with_name(f"{config.arch}_MODEL_CARD.md").write_text(text)
        console.print(f"installed as llmdr's own {config.arch} weights: {target} (--policy {config.arch})")


def _export_team(config: Any, out: Path, precision: str, metadata: dict[str, str]) -> Any:
    """``best.pth`` -> ``best.onnx`` (and ``best.PRECISION.onnx``); prints sizes and the precision's action agreement."""
    from llmdr.learned.scenarios import validation_instances
    from llmdr.learned.team_export import export_trained

    instances = validation_instances(per_setting=1, tiny=config.tiny_validation)[:3]
    report = export_trained(config.arch, out / "best.pth", out, precision, instances, metadata)
    console.print(ui.labelled("exported", "bold", f"{report.float32} (float32, {report.float32_size / 1e6:.2f} MB)"))
    if precision != "float32":
        console.print(ui.labelled("exported", "bold", f"{report.model} ({precision}, {report.size / 1e6:.2f} MB); argmax actions equal "
                                  f"to float32's on {report.agreement:.2%} of (agent, step) pairs over {report.episodes} episodes"))
    return report
