"""Run configuration, per-episode results and the trajectory file.

Trajectory JSON (``llmdr run --out run.json``)::

    {"format": "llmdr-trajectory/1", "instance": str, "grid": [rows of . and @],
     "starts": [[r, c]], "goals": [[r, c]], "paths": [[[r, c] per step 0..T] per agent],
     "success": bool, "steps": T, "max_steps": int, "config": {RunConfig},
     "result": {EpisodeResult}, "events": [{"step", "loop", "candidates", "groups",
     "roles", "decided_by", "resolved_steps", "info"}]}
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.specs import SpecError, parse_options, split_spec
from llmdr.types import IntArray

METHODS = ("base", "llmdr", "shield", "pibt", "lacam")
METHOD_OPTIONS: dict[str, tuple[str, ...]] = {"lacam": ("time", "refine")}
"""The options each method kind takes in ``RunConfig.method`` (``lacam:time=2,refine=1``)."""
TRAJECTORY_FORMAT = "llmdr-trajectory/1"


SEMANTICS = ("dhc", "pogema")
"""Step rules of the environment (:func:`llmdr.env.make_env`): ``dhc``, the DHC/DCC rules the paper
used (agents stay on the map at their goals); ``pogema``, POGEMA's MAPF task (``on_target="finish"``:
an agent leaves the map when it reaches its goal; ``collision_system="priority"``)."""
POGEMA_METRICS = ("CSR", "ISR", "SoC", "makespan")
"""The metric names POGEMA reports (see :meth:`EpisodeResult.pogema_metrics`)."""


EXTENSIONS = ("early_replan", "resolve_steps", "block_cost", "escalate", "complete", "pace")
"""Our extensions of the paper's loop, each switchable (see :meth:`RunConfig.paper`)."""


@dataclass(frozen=True)
class RunConfig:
    """Every setting that decides an episode's outcome; recorded in every output.

    Attributes:
        method: ``base`` (policy alone), ``llmdr``, ``shield`` (PIBT over the policy every
            step), ``pibt`` (plain PIBT, no policy) or ``lacam`` (LaCAM, no policy), the last
            with options as a spec: ``lacam:time=2,refine=1`` (seconds for the first solution,
            seconds of LaCAM* refinement; see :func:`check_method`).
        policy: the policy spec, e.g. ``greedy`` or ``greedy:noise=0.1``.
        detector: the detector spec, e.g. ``rules`` or ``none``.
        detection_window: DWL, actions per detection window (>= 1).
        plan_length: EPL, steps per execution plan (>= detection_window).
        seed: seed of every random choice.
        max_steps: step limit; ``None`` takes the instance's.
        early_replan: cut an accepted plan at the onset of a new stall and detect again
            from there (our extension; ``False`` executes whole plans as the paper does).
        resolve_steps: strategized-PIBT steps per resolution, at most ``plan_length``
            (our extension: shorter resolutions waste fewer steps with agents yielding;
            ``None`` is read as ``plan_length``, the paper's resolution length, and stored so).
        block_cost: extra cost of a cell held by a parked agent or a group member on the
            lead's path (our extension; ``0`` is the paper's plain shortest path).
        escalate: escalate recurring deadlocks (radiation -> leader -> local joint plan;
            our extension; ``False`` is the paper's resolver).
        memory: steps within which a deadlock counts as recurring (with ``escalate``).
        complete: with ``escalate``, a recurring knot that strategized PIBT and the joint search
            do not untie is planned with LaCAM in a local region (our extension; ``False`` in the
            paper's loop).
        pace: the agent that sets the reachable makespan (farthest from its goal) is never pushed
            back and is led along its shortest path where the policy would make it lose a step, and an
            accepted plan is cut before such a loss (our extension; ``False`` in the paper's loop).
        semantics: the environment's step rules, one of :data:`SEMANTICS` (``dhc``, the paper's,
            by default; ``pogema`` for POGEMA's MAPF task).
    """

    method: str = "llmdr"
    policy: str = "greedy"
    detector: str = "rules"
    detection_window: int = 4
    plan_length: int = 16
    seed: int = 0
    max_steps: int | None = None
    early_replan: bool = True
    resolve_steps: int | None = 4
    block_cost: float = 10.0
    escalate: bool = True
    memory: int = 40
    complete: bool = True
    pace: bool = True
    semantics: str = "dhc"

    def __post_init__(self) -> None:
        check_method(self.method)
        if self.semantics not in SEMANTICS:
            raise ValueError(f"semantics must be one of {SEMANTICS}, got {self.semantics!r}")
        if self.detection_window < 1:
            raise ValueError(f"detection_window must be >= 1, got {self.detection_window}")
        if self.plan_length < self.detection_window:
            raise ValueError(f"plan_length ({self.plan_length}) must be >= detection_window ({self.detection_window})")
        if self.resolve_steps is not None and self.resolve_steps < 1:
            raise ValueError(f"resolve_steps must be >= 1 or None, got {self.resolve_steps}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be positive, got {self.max_steps}")
        if self.block_cost < 0 or self.memory < 0:
            raise ValueError(f"block_cost and memory must be >= 0, got {self.block_cost} and {self.memory}")
        object.__setattr__(self, "resolve_steps", min(self.plan_length, self.resolve_steps or self.plan_length))
        object.__setattr__(self, "block_cost", float(self.block_cost))

    @property
    def method_kind(self) -> str:
        """The method's kind, without options: ``lacam`` for ``lacam:time=2``."""
        return split_spec(self.method)[0]

    @property
    def method_options(self) -> dict[str, Any]:
        """The method's options: ``{"time": 2}`` for ``lacam:time=2``."""
        return parse_options(split_spec(self.method)[1])

    @property
    def extensions(self) -> tuple[str, ...]:
        """The extensions of :data:`EXTENSIONS` that are on (empty in the paper's loop)."""
        on = {
            "early_replan": self.early_replan,
            "resolve_steps": self.resolve_steps != self.plan_length,
            "block_cost": self.block_cost > 0,
            "escalate": self.escalate,
            "complete": self.escalate and self.complete,
            "pace": self.pace,
        }
        return tuple(name for name in EXTENSIONS if on[name])

    @property
    def is_paper(self) -> bool:
        """Whether this is exactly the paper's loop (no extension on)."""
        return not self.extensions

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def paper(cls, **overrides: Any) -> RunConfig:
        """The paper's LLMDR loop: whole plans executed, ``plan_length``-step resolutions, the lead
        on a plain shortest path, no escalation; ``overrides`` switch single settings back on."""
        return cls(**{**PAPER_SETTINGS, **overrides})

    def digest(self) -> str:
        """A short stable hash of the configuration."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]


def check_method(spec: str) -> dict[str, Any]:
    """Check a method spec (``pibt``, ``lacam:time=2,refine=1``) and return its options.

    Raises:
        ValueError: an unknown kind, options on a kind that takes none, an unknown option,
            or an option that is not a number (``time`` > 0, ``refine`` >= 0).
    """
    kind, arg = split_spec(spec)
    if kind not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {spec!r}")
    try:
        options = parse_options(arg)
    except SpecError as exc:
        raise ValueError(f"method {spec!r}: {exc}") from None
    known = METHOD_OPTIONS.get(kind, ())
    for key, value in options.items():
        if key not in known:
            raise ValueError(f"method {spec!r}: unknown option {key!r}; {kind} takes {', '.join(known) or 'none'}")
        if isinstance(value, str) or value < 0 or (key == "time" and value == 0):
            raise ValueError(f"method {spec!r}: {key} must be a number {'> 0' if key == 'time' else '>= 0'}, got {value!r}")
    return options


def method_spec_label(spec: str) -> str:
    """A method spec as a report label: ``lacam:time=2,refine=1`` -> ``lacam(time=2,refine=1)``."""
    kind, arg = split_spec(spec)
    return f"{kind}({arg})" if arg else kind


PAPER_SETTINGS: dict[str, Any] = {
    "early_replan": False, "resolve_steps": None, "block_cost": 0.0, "escalate": False, "complete": False,
    "pace": False,
}
"""The settings that turn every extension off (:meth:`RunConfig.paper`)."""


@dataclass(frozen=True)
class EpisodeResult:
    """The metrics of one episode.

    Attributes:
        instance: the instance's name; num_agents: its agents.
        success: every agent on its goal at the last step (SR counts these).
        steps: EL, the success step, or ``max_steps`` on failure.
        sum_of_costs: see :func:`sum_of_costs`.
        makespan: ``steps`` on success, ``None`` otherwise.
        lower_bound: the makespan lower bound (longest single-agent shortest path).
        isr: individual success rate, the share of agents on their goal at the last step
            (in ``[0, 1]``; ``1.0`` exactly when ``success``).
        detection_loops: detection windows examined.
        deadlocks: deadlock groups resolved (summed over events).
        deadlocked_agents: distinct agents that were in at least one deadlock group.
        involvements: group memberships summed over groups (an agent in three groups counts
            three times); ``>= deadlocked_agents``.
        wall_time: seconds of the episode.
        extra: e.g. ``{"detector": {summed numeric detector info}}``.
    """

    instance: str
    num_agents: int
    success: bool
    steps: int
    sum_of_costs: int
    makespan: int | None
    lower_bound: int
    isr: float = 0.0
    detection_loops: int = 0
    deadlocks: int = 0
    deadlocked_agents: int = 0
    involvements: int = 0
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def pogema_metrics(self) -> dict[str, float | int | None]:
        """The metrics under POGEMA's names (:data:`POGEMA_METRICS`).

        Returns:
            ``CSR`` (1.0 when every agent arrived, else 0.0), ``ISR`` (the share that arrived),
            ``SoC`` (sum of costs) and ``makespan`` (``None`` on failure). Under ``pogema``
            semantics an agent's cost is the step it reached its goal and left the map.
        """
        return {"CSR": 1.0 if self.success else 0.0, "ISR": self.isr, "SoC": self.sum_of_costs,
                "makespan": self.makespan}

    @classmethod
    def measure(
        cls, instance: str, paths: IntArray, goals: IntArray, lower_bound: int, events: list[dict[str, Any]],
        detection_loops: int = 0, wall_time: float = 0.0, extra: dict[str, Any] | None = None,
    ) -> EpisodeResult:
        """The metrics of an episode from its paths and events (the runner and the validator both use this).

        Args:
            instance: the instance's name.
            paths: ``(num_agents, T + 1, 2)``; goals: ``(num_agents, 2)``.
            lower_bound: the instance's makespan lower bound.
            events: the recorded resolutions (``{"groups": [{"agent_id": [ids]}]}`` each).
            detection_loops, wall_time, extra: copied as they are.

        Returns:
            The result; ``steps`` is ``T`` and ``success`` means every agent is on its goal at ``T``.
        """
        steps = int(paths.shape[1]) - 1
        isr = individual_success_rate(paths, goals)
        success = isr == 1.0
        counts = group_counts(events)
        return cls(
            instance=instance, num_agents=int(paths.shape[0]), success=success, steps=steps,
            sum_of_costs=sum_of_costs(paths, goals), makespan=steps if success else None, lower_bound=lower_bound,
            isr=isr, detection_loops=detection_loops, deadlocks=counts.groups, deadlocked_agents=counts.agents,
            involvements=counts.involvements, wall_time=wall_time, extra=dict(extra or {}),
        )


def sum_of_costs(paths: IntArray, goals: IntArray) -> int:
    """Sum over agents of the step after which each stays on its goal to the end.

    Args:
        paths: ``(num_agents, T + 1, 2)``; goals: ``(num_agents, 2)``.
    """
    off = (paths != goals[:, None, :]).any(axis=2)  # (N, T+1)
    t1 = off.shape[1]
    last_off = np.where(off.any(axis=1), t1 - 1 - np.argmax(off[:, ::-1], axis=1), -1)
    return int((last_off + 1).sum())


def individual_success_rate(paths: IntArray, goals: IntArray) -> float:
    """ISR: the share of agents on their goal at the last step, in ``[0, 1]`` (``1.0`` for no agents).

    Args:
        paths: ``(num_agents, T + 1, 2)``; goals: ``(num_agents, 2)``.
    """
    if paths.shape[0] == 0:
        return 1.0
    return float((paths[:, -1] == goals).all(axis=1).mean())


@dataclass(frozen=True)
class GroupCounts:
    """Deadlock groups in a list of events: ``groups``, distinct ``agents``, ``involvements``."""

    groups: int
    agents: int
    involvements: int


def group_counts(events: list[dict[str, Any]]) -> GroupCounts:
    """Count the deadlock groups of recorded events (each ``{"groups": [{"agent_id": [ids]}]}``).

    Returns:
        The number of groups, of distinct agents in any group, and of memberships summed
        over groups.
    """
    members = [g["agent_id"] for e in events for g in e["groups"]]
    distinct = {int(a) for ids in members for a in ids}
    return GroupCounts(len(members), len(distinct), sum(len(ids) for ids in members))


@dataclass
class Trajectory:
    """An episode's full record: enough to validate, render and re-score it."""

    instance: str
    grid: list[str]
    starts: list[list[int]]
    goals: list[list[int]]
    paths: list[list[list[int]]]
    success: bool
    steps: int
    max_steps: int
    config: dict[str, Any]
    result: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"format": TRAJECTORY_FORMAT, **asdict(self)}

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), separators=(",", ":")))
        return p

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        doc = json.loads(Path(path).read_text())
        doc.pop("format", None)
        return cls(**doc)
