"""The ``llmdr`` command line. It only calls the public API.

Sub-commands of other subsystems live in their own modules and are registered at the
bottom of this file (one line each).
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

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
from llmdr.outputs import check_output_path
from llmdr.ui import make_console

app = typer.Typer(help="LLM-driven deadlock detection and resolution for learned MAPF policies.", no_args_is_help=True, rich_markup_mode=None)
console = make_console()

DEFAULT_AGENTS = 48
DEFAULT_SEED = 7  # the demo instance's draw when --seed is not given
DEFAULT_MAP_AGENTS = 16
RENDER_SUFFIXES = (".svg", ".gif", ".png", ".html", ".htm")  # as llmdr.render.files accepts
SEED_HELP = ("seed of the instance draw and of every random choice of the run (policy sampling, PIBT "
             "tie-breaks); a seed= in --policy wins for the policy. Default: 0, and the demo instance "
             f"is drawn with seed {DEFAULT_SEED}")


def default_instance(num_agents: int = DEFAULT_AGENTS, seed: int = DEFAULT_SEED) -> Instance:
    """The built-in demo: the paper's warehouse layout with random starts and goals."""
    grid = warehouse_map("warehouse-10-20-10-2-1")
    return random_instance(grid, num_agents, seed=seed, max_steps=512, name=f"demo-warehouse-{num_agents}a-s{seed}")


def load_run_instance(
    map_file: Path | None, scen: Path | None, agents: int | None, instances: str | None, index: int,
    seed: int | None, data: Path | None,
) -> Instance:
    """The instance chosen by ``llmdr run``'s options.

    Args:
        map_file, scen, agents, instances, index, data: the options of the same names.
        seed: ``--seed``; ``None`` draws a random instance with seed 0 (the demo: :data:`DEFAULT_SEED`).

    Returns:
        The instance; ``typer.BadParameter`` for options that do not go together.
    """
    if agents is not None and agents < 1:
        raise typer.BadParameter(f"--agents must be >= 1, got {agents}")
    if scen is not None and map_file is None:
        raise typer.BadParameter("--scen needs --map (the map the scenario is for)")
    if instances is not None:
        inst_set = load_instance_set(instances, data=data)
        if not 0 <= index < len(inst_set):
            raise typer.BadParameter(f"--index {index} is outside 0..{len(inst_set) - 1}")
        return inst_set.instances[index]
    if map_file is not None:
        grid = read_map(map_file)
        if scen is not None:
            return read_scen(scen, grid, agents)
        return random_instance(grid, DEFAULT_MAP_AGENTS if agents is None else agents, seed=seed or 0)
    return default_instance(DEFAULT_AGENTS if agents is None else agents, DEFAULT_SEED if seed is None else seed)


def check_run_outputs(out: Path | None, render: Path | None) -> None:
    """Raise :class:`llmdr.outputs.OutputPathError` for an ``--out`` or ``--render`` that cannot be written."""
    if out is not None:
        check_output_path(out, (".json",), "--out")
    if render is not None:
        check_output_path(render, RENDER_SUFFIXES, "--render")


def _warning_line(seen: set[str]) -> Callable[..., None]:
    """A ``warnings.showwarning`` that prints each distinct warning once as a ``warning:`` line."""

    def show(message: Warning | str, *args: Any, **kwargs: Any) -> None:
        text = str(message)
        if text not in seen:
            seen.add(text)
            console.print(ui.labelled("warning:", "yellow", text), soft_wrap=True)

    return show


def run_methods(method: str | None, shield: str) -> list[str]:
    """The methods ``llmdr run`` runs: ``--method``, else base and llmdr; ``--shield pibt`` turns base into shield."""
    if shield not in ("none", "pibt"):
        raise typer.BadParameter(f"--shield must be none or pibt, got {shield!r}")
    methods = [method] if method else ["base", "llmdr"]
    return ["shield" if m == "base" and shield == "pibt" else m for m in methods]


def _run_configs(inst: Instance, configs: list[RunConfig], detector: Any) -> tuple[list[tuple[str, EpisodeResult]], Any]:
    """One episode per config; warnings (a step limit below the lower bound) print once each as ``warning:``."""
    rows: list[tuple[str, EpisodeResult]] = []
    episode = None
    with warnings.catch_warnings():
        warnings.showwarning = _warning_line(set())
        warnings.simplefilter("always")
        for cfg in configs:
            episode = run_episode(inst, cfg, detector=detector)
            rows.append((method_label(cfg.method, cfg.policy), episode.result))
    return rows, episode


def method_label(method: str, policy: str) -> str:
    """``greedy``, ``greedy+llmdr``, ``greedy+shield`` or ``pibt`` (which uses no policy)."""
    return {"base": policy, "pibt": "pibt"}.get(method, f"{policy}+{method}")


def results_table(rows: list[tuple[str, EpisodeResult]]) -> Table:
    """A rich table of episode results, one row per method (fits 80 columns).

    Args:
        rows: ``(method label, result)`` pairs, one per row.

    Returns:
        The table: success, ISR, EL, SoC, LB, deadlock groups, distinct deadlocked agents and
        wall time (detection loops and involvements are in the result and trajectory files).
    """
    table = Table(title=rows[0][1].instance if rows else "")
    table.add_column("method", justify="left", no_wrap=True)
    for col in ("success", "ISR", "EL", "SoC", "LB", "groups", "agents", "s"):
        table.add_column(col, justify="right")
    table.caption = ("ISR: share of agents on their goal at the end; EL: episode length (max steps on failure); "
                     "SoC: sum of costs; LB: makespan lower bound; groups: deadlock groups resolved; "
                     "agents: distinct agents in them")
    for label, r in rows:
        isr = f"{int(1000 * r.isr + 1e-9) / 10:.1f}".removesuffix(".0") + "%"  # rounded down: 100% only when all arrived
        table.add_row(
            label, "yes" if r.success else "no", isr, str(r.steps), str(r.sum_of_costs), str(r.lower_bound),
            str(r.deadlocks), str(r.deadlocked_agents), f"{r.wall_time:.2f}",
        )
    return table


@app.command()
def run(
    map_file: Annotated[Path | None, typer.Option("--map", help="MovingAI .map file")] = None,
    scen: Annotated[Path | None, typer.Option(help="MovingAI .scen file (with --map)")] = None,
    agents: Annotated[int | None, typer.Option(min=1, help=f"number of agents, >= 1 (default {DEFAULT_AGENTS} on the demo map, {DEFAULT_MAP_AGENTS} with --map)")] = None,
    instances: Annotated[str | None, typer.Option(help="instance set JSON, or e.g. paper100/warehouse_64agents")] = None,
    index: Annotated[int, typer.Option(help="instance index in --instances")] = 0,
    data: Annotated[Path | None, typer.Option(help="data directory (default $LLMDR_DATA)")] = None,
    policy: Annotated[str, typer.Option(help="base policy spec: learned (the shipped model), greedy, onnx:PATH, dhc:CKPT, dcc:CKPT, python:MODULE:FACTORY")] = "learned",
    method: Annotated[str | None, typer.Option(help="base | llmdr | shield | pibt; default: base and llmdr side by side")] = None,
    shield: Annotated[str, typer.Option(help="none | pibt: run the policy through PIBT every step instead of alone (method shield)")] = "none",
    detector: Annotated[str, typer.Option(help="deadlock detector: rules | none | llm (or llm:KEY=VALUE,...)")] = "rules",
    detection_window: Annotated[int, typer.Option(help="DWL: actions per detection window")] = 4,
    plan_length: Annotated[int, typer.Option(help="EPL: steps per execution plan")] = 16,
    seed: Annotated[int | None, typer.Option(help=SEED_HELP)] = None,
    max_steps: Annotated[int | None, typer.Option(min=1, help="step limit (default: the instance's; a random or .scen instance: max(256, 2*(height+width), 2*lower bound))")] = None,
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
        check_run_outputs(out, render)
        inst = load_run_instance(map_file, scen, agents, instances, index, seed, data)
        methods = run_methods(method, shield)
        llm = llm_cli.run_detector(
            detector, model=model, base_url=base_url, api_key_env=api_key_env, prompt=prompt, gate=gate,
            fallback=fallback, cache=cache, cache_dir=cache_dir, trace=trace, timeout=llm_timeout,
        )
        configs = [RunConfig(m, policy, llm.spec if llm else detector, detection_window, plan_length, seed or 0, max_steps)
                   for m in methods]
        rows, episode = _run_configs(inst, configs, llm)
    except (LlmdrError, ValueError, OSError) as exc:
        console.print(ui.labelled("error:", "red", exc), soft_wrap=True)  # one line, however long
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
