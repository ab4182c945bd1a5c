"""``llmdr run``: one episode per method on one instance, side by side.

Its options come in four groups, each a frozen dataclass that builds what it names:
:class:`InstanceOptions` -> the :class:`~llmdr.Instance`, :class:`LoopOptions` -> the
:class:`~llmdr.RunConfig` of each method, :class:`~llmdr.cli.llm.LlmOptions` -> the LLM
detector, :class:`OutputOptions` -> the files written. ``--paper`` runs exactly the paper's
loop (:data:`llmdr.results.PAPER_SETTINGS`); each extension flag given explicitly overrides
it, so ``--paper --early-replan`` measures that extension alone.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar

import typer
from rich.table import Table

from llmdr import (
    Episode,
    EpisodeResult,
    Instance,
    LlmdrError,
    RunConfig,
    load_instance_set,
    random_instance,
    read_map,
    read_scen,
    run_episode,
    ui,
    warehouse_map,
)
from llmdr.cli.llm import LlmOptions
from llmdr.cli.options import grouped
from llmdr.cli.render import render_trajectory
from llmdr.llm import LLMDetector, usage_line
from llmdr.outputs import check_output_path
from llmdr.results import EXTENSIONS, PAPER_SETTINGS, method_spec_label
from llmdr.ui import make_console

console = make_console()

DEFAULT_AGENTS = 48
DEFAULT_SEED = 7  # the demo instance's draw when --seed is not given
DEFAULT_MAP_AGENTS = 16
RENDER_SUFFIXES = (".svg", ".gif", ".png", ".html", ".htm")  # as llmdr.render.files accepts
DEFAULTS = RunConfig()  # the extension settings' defaults, quoted in --help
SEED_HELP = ("seed of the instance draw and of every random choice of the run (policy sampling, PIBT "
             "tie-breaks); a seed= in --policy wins for the policy. Default: 0, and the demo instance "
             f"is drawn with seed {DEFAULT_SEED}")


def default_instance(num_agents: int = DEFAULT_AGENTS, seed: int = DEFAULT_SEED) -> Instance:
    """The built-in demo: the paper's warehouse layout with random starts and goals."""
    grid = warehouse_map("warehouse-10-20-10-2-1")
    return random_instance(grid, num_agents, seed=seed, max_steps=512, name=f"demo-warehouse-{num_agents}a-s{seed}")


@dataclass(frozen=True)
class InstanceOptions:
    """Which instance to run: the demo, a map (with a scenario), or one of an instance set."""

    PANEL: ClassVar[str] = "Instance"

    map_file: Annotated[Path | None, typer.Option("--map", help="MovingAI .map file")] = None
    scen: Annotated[Path | None, typer.Option(help="MovingAI .scen file (with --map)")] = None
    agents: Annotated[int | None, typer.Option(min=1, help=f"number of agents, >= 1 (default {DEFAULT_AGENTS} on the demo map, {DEFAULT_MAP_AGENTS} with --map)")] = None
    instances: Annotated[str | None, typer.Option(help="instance set JSON, or e.g. paper100/warehouse_64agents")] = None
    index: Annotated[int, typer.Option(help="instance index in --instances")] = 0
    data: Annotated[Path | None, typer.Option(help="data directory (default $LLMDR_DATA)")] = None
    seed: Annotated[int | None, typer.Option(help=SEED_HELP)] = None

    def instance(self) -> Instance:
        """The instance these options name.

        Returns:
            The ``--index``-th of ``--instances``; else ``--scen`` on ``--map``; else ``--agents``
            random starts and goals on ``--map`` (seed ``--seed`` or 0); else the demo instance
            (seed ``--seed`` or :data:`DEFAULT_SEED`).

        Raises:
            typer.BadParameter: options that do not go together, or an index out of range.
        """
        if self.scen is not None and self.map_file is None:
            raise typer.BadParameter("--scen needs --map (the map the scenario is for)")
        if self.instances is not None:
            inst_set = load_instance_set(self.instances, data=self.data)
            if not 0 <= self.index < len(inst_set):
                raise typer.BadParameter(f"--index {self.index} is outside 0..{len(inst_set) - 1}")
            return inst_set.instances[self.index]
        if self.map_file is not None:
            grid = read_map(self.map_file)
            if self.scen is not None:
                return read_scen(self.scen, grid, self.agents)
            return random_instance(grid, DEFAULT_MAP_AGENTS if self.agents is None else self.agents, seed=self.seed or 0)
        agents = DEFAULT_AGENTS if self.agents is None else self.agents
        return default_instance(agents, DEFAULT_SEED if self.seed is None else self.seed)


@dataclass(frozen=True)
class LoopOptions:
    """What runs on the instance: the methods, the policy, the detector, and the LLMDR loop's settings."""

    PANEL: ClassVar[str] = "Method and LLMDR loop"

    method: Annotated[str | None, typer.Option(help="base | llmdr | shield (PIBT over the policy every step) | pibt | lacam (complete search, no policy; options: lacam:time=SECONDS,refine=SECONDS, default time=5, refine=0); default: base and llmdr side by side")] = None
    policy: Annotated[str, typer.Option(help="base policy spec: learned (the shipped model), greedy, onnx:PATH, dhc | dcc | primal | sacha | eph (llmdr's own weights), dhc:CKPT, dcc:CKPT, primal:CKPT, sacha:CKPT, eph:CKPT (eph:CKPT,full=1 tricks; eph:CKPT,ensemble=1 EPH's ensemble), python:MODULE:FACTORY, pogema:astar, pogema:MODULE:FACTORY (the pogema extra)")] = "learned"
    detector: Annotated[str, typer.Option(help="deadlock detector: rules | none | llm (or llm:KEY=VALUE,...)")] = "rules"
    detection_window: Annotated[int, typer.Option(help="DWL: actions per detection window")] = 4
    plan_length: Annotated[int, typer.Option(help="EPL: steps per execution plan")] = 16
    max_steps: Annotated[int | None, typer.Option(min=1, help="step limit (default: the instance's; a random or .scen instance: max(256, 2*(height+width), 2*lower bound))")] = None
    paper: Annotated[bool, typer.Option("--paper", help="exactly the paper's loop: whole plans executed, EPL-long resolutions, the lead on a plain shortest path, no escalation; an extension flag given as well switches that one back on")] = False
    early_replan: Annotated[bool | None, typer.Option("--early-replan/--no-early-replan", help="cut a plan at the onset of a new stall and detect again from there (default: on; off with --paper)")] = None
    resolve_steps: Annotated[int | None, typer.Option(min=1, help=f"strategized-PIBT steps per resolution, at most EPL (default: {DEFAULTS.resolve_steps}; EPL with --paper)")] = None
    block_cost: Annotated[float | None, typer.Option(min=0.0, help=f"extra cost of a cell held by a parked agent or a group member on the lead's path (default: {DEFAULTS.block_cost:g}; 0 with --paper)")] = None
    escalate: Annotated[bool | None, typer.Option("--escalate/--no-escalate", help="escalate recurring deadlocks: radiation, then a leader, then a local joint plan (default: on; off with --paper)")] = None
    memory: Annotated[int | None, typer.Option(min=0, help=f"steps within which a deadlock counts as recurring, with --escalate (default: {DEFAULTS.memory})")] = None
    complete: Annotated[bool | None, typer.Option("--complete/--no-complete", help="with --escalate: plan a knot the joint search cannot untie with LaCAM in a local region (default: on; off with --paper)")] = None
    pace: Annotated[bool | None, typer.Option("--pace/--no-pace", help="the agent that sets the makespan is never pushed back and is led where the policy would make it lose a step (default: on; off with --paper)")] = None
    semantics: Annotated[str, typer.Option(help="environment rules: dhc (the paper's DHC/DCC rules: agents stay on the map at their goals) | pogema (POGEMA's MAPF task: an agent leaves the map on reaching its goal, moves in index order); recorded in the result")] = "dhc"

    def methods(self) -> list[str]:
        """``--method``, or ``base`` and ``llmdr`` side by side."""
        return [self.method] if self.method else ["base", "llmdr"]

    def extension_settings(self) -> dict[str, Any]:
        """The extension settings of :class:`~llmdr.RunConfig`: the paper's with ``--paper``, then
        each flag given explicitly (the others keep :class:`~llmdr.RunConfig`'s defaults)."""
        given = {"early_replan": self.early_replan, "resolve_steps": self.resolve_steps,
                 "block_cost": self.block_cost, "escalate": self.escalate, "memory": self.memory,
                 "complete": self.complete, "pace": self.pace}
        return {**(PAPER_SETTINGS if self.paper else {}), **{k: v for k, v in given.items() if v is not None}}

    def configs(self, seed: int, detector: str) -> list[RunConfig]:
        """One :class:`~llmdr.RunConfig` per method (``ValueError`` for a bad setting).

        Args:
            seed: the run's seed.
            detector: the detector spec to record (an LLM detector's full spec).
        """
        settings = self.extension_settings()
        return [RunConfig(m, self.policy, detector, self.detection_window, self.plan_length, seed, self.max_steps,
                          **settings, semantics=self.semantics) for m in self.methods()]


@dataclass(frozen=True)
class OutputOptions:
    """The files ``llmdr run`` writes, checked before anything runs."""

    PANEL: ClassVar[str] = "Output"

    out: Annotated[Path | None, typer.Option(help="write the (last) trajectory JSON here")] = None
    render: Annotated[Path | None, typer.Option(help="also render the (last) episode: .svg, .gif, .png or .html")] = None

    def check(self) -> None:
        """Raise :class:`llmdr.outputs.OutputPathError` for an ``--out`` or ``--render`` that cannot be written."""
        if self.out is not None:
            check_output_path(self.out, (".json",), "--out")
        if self.render is not None:
            check_output_path(self.render, RENDER_SUFFIXES, "--render")

    def write(self, episode: Episode, trace: Path | None) -> None:
        """Save the trajectory (``--out``) and render it (``--render``; the LLM ``trace`` shown in HTML)."""
        if self.out is not None:
            episode.trajectory.save(self.out)
            console.print(f"trajectory written to {self.out}")
        if self.render is not None:
            render_trajectory(episode.trajectory.to_dict(), self.render, trace=trace)


def method_label(config: RunConfig) -> str:
    """``greedy``, ``greedy+llmdr``, ``greedy+shield``, ``pibt`` or ``lacam(time=2)`` (which use no policy);
    an LLMDR loop without every extension says so: ``greedy+llmdr(paper)``, ``greedy+llmdr(early_replan+escalate)``."""
    if config.method_kind == "lacam":
        return method_spec_label(config.method)
    label = {"base": config.policy, "pibt": "pibt"}.get(config.method, f"{config.policy}+{config.method}")
    if config.method != "llmdr" or len(config.extensions) == len(EXTENSIONS):
        return label
    return f"{label}({'+'.join(config.extensions) or 'paper'})"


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


@contextmanager
def warnings_as_lines() -> Iterator[None]:
    """Inside: each distinct warning (e.g. a step limit below the lower bound) prints once as ``warning:``."""
    with warnings.catch_warnings():
        warnings.showwarning = _warning_line(set())
        warnings.simplefilter("always")
        yield


def _warning_line(seen: set[str]) -> Callable[..., None]:
    def show(message: Warning | str, *args: Any, **kwargs: Any) -> None:
        if str(message) not in seen:
            seen.add(str(message))
            ui.warning(console, message)

    return show


def run_configs(inst: Instance, configs: list[RunConfig], detector: LLMDetector | None) -> list[Episode]:
    """One episode per config (``detector`` replaces the one a config names, when given)."""
    with warnings_as_lines():
        return [run_episode(inst, cfg, detector=detector) for cfg in configs]


def fail(exc: BaseException) -> typer.Exit:
    """Print ``exc`` as one ``error:`` line (however long); the exit to raise (status 2)."""
    ui.error(console, exc)
    return typer.Exit(2)


@grouped
def run(instance: InstanceOptions, loop: LoopOptions, llm: LlmOptions, output: OutputOptions) -> None:
    """Run one episode: by default the policy alone and with LLMDR, side by side."""
    try:
        output.check()
        inst = instance.instance()
        loop.configs(instance.seed or 0, loop.detector)  # a bad setting stops here, before the endpoint is asked
        if loop.paper and llm.llm_scope is None and loop.detector.split(":")[0] == "llm":  # the paper's one prompt
            llm = dataclasses.replace(llm, llm_scope="fleet")
        detector = llm.detector(loop.detector)
    except (LlmdrError, ValueError, OSError) as exc:
        raise fail(exc) from None
    try:
        configs = loop.configs(instance.seed or 0, detector.spec if detector else loop.detector)
        episodes = run_configs(inst, configs, detector)
        rows = [(method_label(c), e.result) for c, e in zip(configs, episodes, strict=True)]
        console.print(results_table(rows))
        if detector is not None:
            console.print(usage_line(detector.summary()), soft_wrap=True)
    except (LlmdrError, ValueError, OSError) as exc:
        raise fail(exc) from None
    finally:
        if detector is not None:
            detector.close()
    if episodes:
        output.write(episodes[-1], llm.trace)
