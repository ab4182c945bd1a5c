"""The ``llmdr`` command line. It only calls the public API.

Sub-commands of other subsystems live in their own modules and are registered at the
bottom of this file (one line each).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

import llmdr
from llmdr import (
    EpisodeResult,
    Instance,
    LlmdrError,
    RunConfig,
    commands_bench,
    commands_render,
    commands_train,
    load_instance_set,
    random_instance,
    read_map,
    read_scen,
    run_episode,
    ui,
    validate_trajectory_file,
    warehouse_map,
)
from llmdr.llm import cli as llm_cli
from llmdr.ui import make_console

app = typer.Typer(help="LLM-driven deadlock detection and resolution for learned MAPF policies.", no_args_is_help=True, rich_markup_mode=None)
console = make_console()

DEFAULT_AGENTS = 48
DEFAULT_SEED = 7


def default_instance(num_agents: int = DEFAULT_AGENTS, seed: int = DEFAULT_SEED) -> Instance:
    """The built-in demo: the paper's warehouse layout with random starts and goals."""
    grid = warehouse_map("warehouse-10-20-10-2-1")
    return random_instance(grid, num_agents, seed=seed, max_steps=512, name=f"demo-warehouse-{num_agents}a-s{seed}")


def load_run_instance(
    map_file: Path | None, scen: Path | None, agents: int | None, instances: str | None, index: int, seed: int,
    data: Path | None,
) -> Instance:
    """The instance chosen by ``llmdr run``'s options."""
    if instances is not None:
        inst_set = load_instance_set(instances, data=data)
        if not 0 <= index < len(inst_set):
            raise typer.BadParameter(f"--index {index} is outside 0..{len(inst_set) - 1}")
        return inst_set.instances[index]
    if map_file is not None:
        grid = read_map(map_file)
        if scen is not None:
            return read_scen(scen, grid, agents)
        return random_instance(grid, agents or 16, seed=seed)
    return default_instance(agents or DEFAULT_AGENTS, seed if seed != 0 else DEFAULT_SEED)


def method_label(method: str, policy: str) -> str:
    """``greedy``, ``greedy+llmdr``, ``greedy+shield`` or ``pibt`` (which uses no policy)."""
    return {"base": policy, "pibt": "pibt"}.get(method, f"{policy}+{method}")


def results_table(rows: list[tuple[str, EpisodeResult]]) -> Table:
    """A rich table of episode results, one row per method."""
    table = Table(title=rows[0][1].instance if rows else "")
    table.add_column("method", justify="left", no_wrap=True)
    for col in ("success", "EL", "SoC", "LB", "loops", "groups", "agents", "s"):
        table.add_column(col, justify="right")
    table.caption = "EL: episode length (max steps on failure); SoC: sum of costs; LB: makespan lower bound; groups: deadlock groups resolved"
    for label, r in rows:
        table.add_row(
            label, "yes" if r.success else "no", str(r.steps), str(r.sum_of_costs), str(r.lower_bound),
            str(r.detection_loops), str(r.deadlocks), str(r.agents_involved), f"{r.wall_time:.2f}",
        )
    return table


@app.command()
def run(
    map_file: Annotated[Path | None, typer.Option("--map", help="MovingAI .map file")] = None,
    scen: Annotated[Path | None, typer.Option(help="MovingAI .scen file (with --map)")] = None,
    agents: Annotated[int | None, typer.Option(help="number of agents")] = None,
    instances: Annotated[str | None, typer.Option(help="instance set JSON, or e.g. paper100/warehouse_64agents")] = None,
    index: Annotated[int, typer.Option(help="instance index in --instances")] = 0,
    data: Annotated[Path | None, typer.Option(help="data directory (default $LLMDR_DATA)")] = None,
    policy: Annotated[str, typer.Option(help="base policy spec: learned (the shipped model), greedy, onnx:PATH, dhc:CKPT, dcc:CKPT, python:MODULE:FACTORY")] = "learned",
    method: Annotated[str | None, typer.Option(help="base | llmdr | shield | pibt; default: base and llmdr side by side")] = None,
    shield: Annotated[str, typer.Option(help="none | pibt: run the policy through PIBT every step instead of alone (method shield)")] = "none",
    detector: Annotated[str, typer.Option(help="deadlock detector: rules | none | llm (or llm:KEY=VALUE,...)")] = "rules",
    detection_window: Annotated[int, typer.Option(help="DWL: actions per detection window")] = 4,
    plan_length: Annotated[int, typer.Option(help="EPL: steps per execution plan")] = 16,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    max_steps: Annotated[int | None, typer.Option(help="step limit (default: the instance's)")] = None,
    out: Annotated[Path | None, typer.Option(help="write the (last) trajectory JSON here")] = None,
    render: Annotated[Path | None, typer.Option(help="also render the (last) episode: .svg, .gif, .png or .html")] = None,
    model: llm_cli.ModelOpt = None,
    base_url: llm_cli.BaseUrlOpt = None,
    api_key_env: llm_cli.ApiKeyEnvOpt = None,
    prompt: llm_cli.PromptOpt = None,
    gate: llm_cli.GateOpt = None,
    fallback: llm_cli.FallbackOpt = None,
    cache: llm_cli.CacheOpt = None,
    cache_dir: llm_cli.CacheDirOpt = None,
    trace: llm_cli.TraceOpt = None,
    llm_timeout: llm_cli.TimeoutOpt = None,
) -> None:
    """Run one episode: by default the policy alone and with LLMDR, side by side."""
    try:
        inst = load_run_instance(map_file, scen, agents, instances, index, seed, data)
        if shield not in ("none", "pibt"):
            raise typer.BadParameter(f"--shield must be none or pibt, got {shield!r}")
        methods = [method] if method else ["base", "llmdr"]
        if shield == "pibt":
            methods = ["shield" if m == "base" else m for m in methods]
        rows = []
        episode = None
        llm = llm_cli.run_detector(
            detector, model=model, base_url=base_url, api_key_env=api_key_env, prompt=prompt, gate=gate,
            fallback=fallback, cache=cache, cache_dir=cache_dir, trace=trace, timeout=llm_timeout,
        )
        for m in methods:
            cfg = RunConfig(m, policy, llm.spec if llm else detector, detection_window, plan_length, seed, max_steps)
            episode = run_episode(inst, cfg, detector=llm)
            rows.append((method_label(m, policy), episode.result))
    except (LlmdrError, ValueError, FileNotFoundError) as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    console.print(results_table(rows))
    if llm is not None:
        console.print(llm_cli.usage_line(llm.summary()))
        llm.close()
    if out is not None and episode is not None:
        episode.trajectory.save(out)
        console.print(f"trajectory written to {out}")
    if render is not None and episode is not None:
        commands_render.render_trajectory(episode.trajectory.to_dict(), render, trace=trace)


@app.command()
def validate(path: Annotated[Path, typer.Argument(help="trajectory JSON written by llmdr run --out")]) -> None:
    """Check a trajectory: legal moves, no vertex or swap conflicts, correct success and steps."""
    try:
        doc = validate_trajectory_file(path)
    except (LlmdrError, ValueError, OSError, json.JSONDecodeError) as exc:
        console.print(ui.labelled("invalid:", "red", f"{exc}"))
        raise typer.Exit(1) from None
    console.print(ui.labelled("valid:", "green", f"{len(doc['paths'])} agents, {doc.get('steps')} steps, success={doc.get('success')}"))


@app.command()
def version() -> None:
    """Print the llmdr version."""
    console.print(llmdr.__version__)


def main() -> None:
    """Entry point of the ``llmdr`` script."""
    app()


# -- sub-commands registered by other subsystems (one line each) ---------------------------
app.command("train")(commands_train.train)
app.command("render")(commands_render.render)
app.add_typer(llm_cli.app, name="llm")
commands_bench.register(app)
