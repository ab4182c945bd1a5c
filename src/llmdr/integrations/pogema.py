"""POGEMA (Skrynnik et al.) around llmdr: configs, observations, policies, benchmark instances.

Needs the ``pogema`` extra (``pip install 'llmdr[pogema]'``: pogema 1.4.0, pogema-toolbox 0.1.1);
the module itself imports without it, and every function that needs POGEMA imports it when
called (:func:`require_pogema` names the extra when it is missing).

Coordinates: POGEMA's ``agents_xy`` / ``targets_xy`` are ``(row, col)`` despite the name
(``GridConfig.check_positions`` bounds ``x`` by the height, ``MOVES[1] = [-1, 0]`` is "up"), so
they convert to llmdr's ``(row, col)`` unchanged; POGEMA's action order (stay, up, down, left,
right) is llmdr's :class:`~llmdr.types.Action`.

* :func:`instance_from_config` / :func:`to_grid_config`: a ``GridConfig`` <-> an :class:`Instance`.
* :func:`pogema_observations`: the observations POGEMA's ``Pogema`` env gives (``POMAPF``,
  ``MAPF`` or ``default``), built from an llmdr :class:`~llmdr.env.Env` (``PogemaEnv`` hides
  arrived agents from the ``agents`` channel as POGEMA does).
* :class:`PogemaPolicy`: an object with POGEMA's ``act(observations)`` (and ``reset_states()``)
  as an llmdr base policy (``--policy pogema:astar``, ``--policy pogema:MODULE:FACTORY``).
* :func:`benchmark_configs` / :func:`export_set`: the POGEMA benchmark's MAPF instances.

POGEMA 1.4.0's ``collision_system="soft"`` loses agents from the ``agents`` channel when one
follows another (``move_without_checks`` clears the cell the leader just entered):
:func:`soft_collision_bug_present` detects it; llmdr never uses that mode (:func:`to_grid_config`
refuses it) and builds its observations from the positions, which has no such fault.
"""

from __future__ import annotations

import copy
import importlib
import json
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.grid import Grid
from llmdr.instance import Instance, make_instance
from llmdr.types import NUM_ACTIONS, FloatArray, IntArray

OBSERVATION_TYPES = ("POMAPF", "MAPF", "default")
DEFAULT_OBS_RADIUS = 5  # GridConfig's default
EXTRA_HINT = "pip install 'llmdr[pogema]'"


def require_pogema() -> ModuleType:
    """The ``pogema`` package; ``ImportError`` naming the extra when it is not installed."""
    try:
        return importlib.import_module("pogema")
    except ImportError as exc:
        raise ImportError(f"the POGEMA integration needs pogema: {EXTRA_HINT} ({exc})") from exc


# -- conversions --------------------------------------------------------------------------------
def instance_from_config(grid_config: Any, name: str | None = None) -> Instance:
    """The llmdr instance of a POGEMA ``GridConfig``, built by POGEMA's own ``Grid``.

    Args:
        grid_config: a ``GridConfig`` (a map string or list, a registered ``map_name``, or a
            generated map from ``size``/``density``/``seed``; ``agents_xy``/``targets_xy`` given or
            generated from ``seed``, ``possible_*_xy`` included).
        name: the instance's label (default: the config's ``map_name``, else ``pogema-seed{seed}``).

    Returns:
        The validated instance; its ``max_steps`` is ``max_episode_steps``. The collision system
        and ``on_target`` are not part of an instance: choose ``semantics="pogema"`` for the run.
    """
    pogema_grid = importlib.import_module(f"{require_pogema().__name__}.grid")
    g = pogema_grid.Grid(grid_config)
    obstacles = np.asarray(g.get_obstacles(ignore_borders=True)) != 0
    label = name or grid_config.map_name or f"pogema-seed{grid_config.seed}"
    grid = Grid(obstacles, name=label)
    return make_instance(grid, g.get_agents_xy(ignore_borders=True), g.get_targets_xy(ignore_borders=True),
                         max_steps=int(grid_config.max_episode_steps), name=label)


def to_grid_config(instance: Instance, obs_radius: int = DEFAULT_OBS_RADIUS, seed: int | None = None,
                   observation_type: str = "POMAPF", **overrides: Any) -> Any:
    """The POGEMA ``GridConfig`` of ``instance`` (``on_target="finish"``, ``collision_system="priority"``).

    Args:
        instance: the problem; its map, starts, goals and ``max_steps`` are carried over.
        obs_radius: POGEMA's view radius.
        seed: the config's seed (POGEMA's random border and action sampling).
        observation_type: ``POMAPF`` (what POGEMA's A* reads), ``MAPF`` or ``default``.
        overrides: more ``GridConfig`` fields; ``collision_system="soft"`` is refused (the
            pogema 1.4.0 observation fault, see the module docstring).

    Returns:
        The config.
    """
    if overrides.get("collision_system") == "soft":
        raise ValueError("collision_system='soft' is refused: pogema 1.4.0 loses following agents from the "
                         "'agents' observation channel in that mode (see soft_collision_bug_present)")
    fields = {
        "map": instance.grid.obstacles.astype(int).tolist(), "agents_xy": instance.starts.tolist(),
        "targets_xy": instance.goals.tolist(), "num_agents": instance.num_agents,
        "max_episode_steps": instance.max_steps, "obs_radius": obs_radius, "seed": seed,
        "on_target": "finish", "collision_system": "priority", "observation_type": observation_type,
        **overrides,
    }
    return require_pogema().GridConfig(**fields)


def soft_collision_bug_present() -> bool:
    """Whether the installed POGEMA drops a following agent from the ``agents`` channel under
    ``collision_system="soft"`` (True for pogema 1.4.0): two agents step right along a corridor."""
    pogema = require_pogema()
    gc = pogema.GridConfig(map=[[0] * 5], agents_xy=[[0, 0], [0, 1]], targets_xy=[[0, 3], [0, 4]], obs_radius=2,
                           collision_system="soft", on_target="finish", max_episode_steps=8)
    env = pogema.pogema_v0(grid_config=gc)
    env.reset()
    env.step([4, 4])
    return bool(env.unwrapped.grid.positions.sum() != 2)


# -- observations -------------------------------------------------------------------------------
def padded_obstacles(grid: Grid, radius: int) -> FloatArray:
    """``(height + 2r, width + 2r)`` obstacles as POGEMA pads them (``empty_outside=True``): the map,
    a ring of obstacles just outside it, free cells beyond."""
    h, w = grid.height + 2 * radius, grid.width + 2 * radius
    out = np.zeros((h, w), dtype=np.float64)
    r = radius
    out[r - 1, r - 1 : w - r + 1] = 1
    out[r - 1 : h - r + 1, r - 1] = 1
    out[h - r, r - 1 : w - r + 1] = 1
    out[r - 1 : h - r + 1, w - r] = 1
    out[r : h - r, r : w - r] = grid.obstacles
    return out


@dataclass(frozen=True)
class PogemaView:
    """What POGEMA's observations of one episode are cut from.

    Attributes:
        obstacles: ``(height + 2r, width + 2r)`` padded obstacles (:func:`padded_obstacles`).
        starts: ``(num_agents, 2)`` start cells (POGEMA's ``xy`` is relative to them).
        radius: the view radius ``r``.
    """

    obstacles: FloatArray
    starts: IntArray
    radius: int

    @classmethod
    def of(cls, instance: Instance, radius: int = DEFAULT_OBS_RADIUS) -> PogemaView:
        return cls(padded_obstacles(instance.grid, radius), np.array(instance.starts), radius)


def _on_map(env: Env) -> np.ndarray:
    """``(num_agents,)`` agents shown in the ``agents`` channel (all of them under DHC rules)."""
    active = getattr(env, "active", None)
    return np.ones(env.num_agents, dtype=bool) if active is None else np.asarray(active)


def _agents_layer(env: Env, view: PogemaView) -> FloatArray:
    layer = np.zeros(view.obstacles.shape, dtype=np.float64)
    pos = env.positions[_on_map(env)] + view.radius
    layer[pos[:, 0], pos[:, 1]] = 1.0
    return layer


def _square_target(rc: tuple[int, int], goal: tuple[int, int], r: int) -> FloatArray:
    """POGEMA's ``get_square_target``: a one at the goal's direction, clipped to the window."""
    out = np.zeros((2 * r + 1, 2 * r + 1))
    dx, dy = rc[0] - goal[0], rc[1] - goal[1]
    dx = min(dx, r) if dx >= 0 else max(dx, -r)
    dy = min(dy, r) if dy >= 0 else max(dy, -r)
    out[r - dx, r - dy] = 1
    return out.astype(np.float32)


def pogema_observations(env: Env, view: PogemaView, observation_type: str = "POMAPF") -> list[Any]:
    """The observations POGEMA gives in ``env``'s state, one per agent, as POGEMA builds them.

    Args:
        env: the llmdr environment (a :class:`~llmdr.env.PogemaEnv` shows only agents on the map).
        view: the episode's padded map and starts.
        observation_type: ``POMAPF`` (dicts ``obstacles``, ``agents`` ``(2r+1, 2r+1)`` float32,
            ``xy``, ``target_xy`` relative to the start), ``MAPF`` (those plus ``global_obstacles``,
            ``global_xy``, ``global_target_xy`` in padded coordinates) or ``default``
            (``(3, 2r+1, 2r+1)`` float32: obstacles, agents, target direction).

    Returns:
        The list, agent order.
    """
    if observation_type not in OBSERVATION_TYPES:
        raise ValueError(f"observation_type must be one of {OBSERVATION_TYPES}, got {observation_type!r}")
    r, agents = view.radius, _agents_layer(env, view)
    out: list[Any] = []
    for (x, y), (sx, sy), (gx, gy) in zip(env.positions.tolist(), view.starts.tolist(), env.goals.tolist()):
        px, py = x + r, y + r
        obst = view.obstacles[px - r : px + r + 1, py - r : py + r + 1].astype(np.float32)
        ag = agents[px - r : px + r + 1, py - r : py + r + 1].astype(np.float32)
        if observation_type == "default":
            out.append(np.concatenate([obst[None], ag[None], _square_target((x, y), (gx, gy), r)[None]]))
            continue
        obs: dict[str, Any] = {"obstacles": obst, "agents": ag, "xy": (x - sx, y - sy), "target_xy": (gx - sx, gy - sy)}
        if observation_type == "MAPF":
            obs.update(global_obstacles=view.obstacles, global_xy=(px, py), global_target_xy=(gx + r, gy + r))
        out.append(obs)
    return out


# -- policies -----------------------------------------------------------------------------------
class PogemaPolicy:
    """An object with POGEMA's policy interface as an llmdr base policy.

    ``algo.act(observations)`` gets :func:`pogema_observations` and returns one action per agent
    (POGEMA's order, which is :class:`~llmdr.types.Action`'s); ``algo.reset_states()`` (when it has
    one) runs at each episode. The actions become one-hot probabilities.

    Look-ahead (LLMDR rolls the policy back with the environment): :meth:`get_state` uses the
    object's own ``get_state()``/``set_state()`` when it has them, a fast copy of the per-agent
    memory for POGEMA's ``BatchAStarAgent``, and ``copy.deepcopy`` otherwise; :meth:`set_state`
    restores a copy, so a state can be restored any number of times.

    Args:
        algo: the POGEMA policy object.
        name: its label in results.
        obs_radius: the view radius its observations are cut with.
        observation_type: ``POMAPF`` (default, what A* reads), ``MAPF`` or ``default``.
    """

    def __init__(self, algo: Any, name: str = "pogema", obs_radius: int = DEFAULT_OBS_RADIUS,
                 observation_type: str = "POMAPF") -> None:
        if not callable(getattr(algo, "act", None)):
            raise PolicyError(f"policy {name!r}: {type(algo).__name__} has no act(observations) method")
        if observation_type not in OBSERVATION_TYPES:
            raise ValueError(f"observation_type must be one of {OBSERVATION_TYPES}, got {observation_type!r}")
        self.algo, self.name = algo, name
        self.obs_radius, self.observation_type = obs_radius, observation_type
        self._view: PogemaView | None = None

    def reset(self, instance: Instance) -> None:
        """Cut the episode's padded map; reset the object's memory (``reset_states``)."""
        self._view = PogemaView.of(instance, self.obs_radius)
        if callable(getattr(self.algo, "reset_states", None)):
            self.algo.reset_states()

    def actions(self, env: Env) -> IntArray:
        """``(num_agents,)`` the object's actions for the current state (advances its memory)."""
        if self._view is None:
            raise PolicyError(f"policy {self.name!r}: action requested before reset()")
        raw = self.algo.act(pogema_observations(env, self._view, self.observation_type))
        acts = np.asarray(raw, dtype=np.int64).reshape(-1)
        if acts.shape != (env.num_agents,) or ((acts < 0) | (acts >= NUM_ACTIONS)).any():
            raise PolicyError(f"policy {self.name!r}: step {env.step_count}: act() returned {list(raw)[:8]!r}..., "
                              f"expected {env.num_agents} actions in 0..{NUM_ACTIONS - 1}")
        return acts

    def action_probs(self, env: Env) -> FloatArray:
        """``(num_agents, 5)`` one-hot of :meth:`actions`."""
        return np.eye(NUM_ACTIONS)[self.actions(env)]

    def get_state(self) -> Any:
        own = getattr(self.algo, "get_state", None)
        if callable(own):
            return own()
        if _is_batch_astar(self.algo):
            return _astar_state(self.algo)
        return copy.deepcopy(self.algo)

    def set_state(self, state: Any) -> None:
        own = getattr(self.algo, "set_state", None)
        if callable(own):
            own(state)
        elif _is_batch_astar(self.algo):
            _astar_restore(self.algo, state)
        else:
            self.algo = copy.deepcopy(state)


def _is_batch_astar(algo: Any) -> bool:
    return type(algo).__name__ == "BatchAStarAgent" and isinstance(getattr(algo, "astar_agents", None), dict)


def _astar_state(algo: Any) -> dict[int, tuple[Any, Any, dict[str, Any]]]:
    """Each A* agent's last cell, obstacle memory (copied) and random state."""
    return {i: (a._saved_xy, a._gm._memory.copy(), copy.deepcopy(a._rnd.bit_generator.state))
            for i, a in algo.astar_agents.items()}


def _astar_restore(algo: Any, state: dict[int, tuple[Any, Any, dict[str, Any]]]) -> None:
    agent_cls = importlib.import_module(f"{require_pogema().__name__}.a_star_policy").AStarAgent
    agents = {}
    for i, (saved, memory, rnd) in state.items():
        a = algo.astar_agents.get(i) or agent_cls()
        a._saved_xy, a._gm._memory = saved, memory.copy()
        a._rnd.bit_generator.state = copy.deepcopy(rnd)
        agents[i] = a
    algo.astar_agents = agents


def policy_from_spec(arg: str) -> PogemaPolicy:
    """The policy of the spec ``pogema:ARG``: ``astar`` (POGEMA's ``BatchAStarAgent``) or
    ``MODULE:FACTORY`` (``FACTORY()`` in an importable module returns an object with ``act``)."""
    if arg.strip() == "astar":
        algo = importlib.import_module(f"{require_pogema().__name__}.a_star_policy").BatchAStarAgent()
        return PogemaPolicy(algo, name="pogema:astar")
    module, sep, factory = arg.rpartition(":")
    if not sep or not module or not factory:
        raise ValueError(f"pogema policy {arg!r}: expected astar or MODULE:FACTORY")
    made = getattr(importlib.import_module(module), factory)()
    return made if isinstance(made, PogemaPolicy) else PogemaPolicy(made, name=f"pogema:{arg}")


# -- the POGEMA benchmark's MAPF instances -------------------------------------------------------
MAX_EPISODE_STEPS = 128  # every MAPF set of the benchmark (its experiments/*-mapf.yaml)
BENCHMARK_AGENTS: dict[str, tuple[int, ...]] = {
    "random": (8, 16, 24, 32, 48, 64), "mazes": (8, 16, 24, 32, 48, 64), "warehouse": (32, 64, 96, 128, 160, 192),
}
MAZE_SIZES = {"width_min": 17, "width_max": 21, "height_min": 17, "height_max": 21}
"""The mazes' size range: the benchmark describes 17x17..21x21 maze maps; pogema-toolbox 0.1.1's
``MazeRangeSettings`` defaults (5..9) give mazes too small for its 64 agents. Not checked against
the published maze maps, which the 0.1.1 wheel does not ship."""
BENCHMARK_SIZE = 128  # maps (random, mazes: seeds 0..127 of the toolbox generators) or seeds (warehouse)
WFI_WAREHOUSE_ROWS = (
    "!" * 46, *(("!@@!@@!" + "$" * 10 + "!" + "$" * 10 + "!" + "$" * 10 + "!@@!@@!",
                 "!@@!@@!" + "#" * 10 + "!" + "#" * 10 + "!" + "#" * 10 + "!@@!@@!",
                 "!@@!@@!" + "$" * 10 + "!" + "$" * 10 + "!" + "$" * 10 + "!@@!@@!",
                 "!" * 46) * 8),
)
"""The benchmark's ``wfi_warehouse`` (33x46) as published in CognitiveAISystems/pogema-benchmark
(``raw_data_LMAPF/03-warehouse/maps.yaml``): ``!`` free, ``@`` possible start, ``$`` possible
target, ``#`` blocked. pogema-toolbox 0.1.1's ``generate_wfi_warehouse`` has no setting that
gives this exact layout, so the map is data; starts and targets come from POGEMA's generator."""

PUBLISHED_CSR: dict[str, dict[str, dict[int, float]]] = {
    "warehouse": {
        "LaCAM": {32: 1.00, 64: 1.00, 192: 1.00},
        "MAPF-GPT-DDG-2M": {32: 1.00, 64: 1.00, 192: 0.56},
        "SCRIMP": {32: 1.00, 64: 1.00, 192: 0.91},
        "EPH": {32: 1.00, 64: 1.00, 192: 0.05},
        "DCC": {32: 0.95, 64: 0.86, 128: 0.12},
    },
}
"""Quoted, not measured here: CSR on ``wfi_warehouse`` (128 seeds) from the POGEMA benchmark's
published raw data, as quoted in llmdr issue 14. The benchmark ran them with
``on_target="nothing"`` and ``collision_system="soft"`` (its experiments/03-warehouse/03-warehouse-mapf.yaml)."""
PUBLISHED_SOURCE = ("POGEMA benchmark (Skrynnik et al., ICLR 2025), published raw data on wfi_warehouse, "
                    "quoted in llmdr issue 14")


def benchmark_maps(kind: str, limit: int | None = None) -> dict[str, str]:
    """The benchmark's maps of one set, by name, from pogema-toolbox's generators.

    Args:
        kind: ``random`` (``validation-random-seed-000..127``), ``mazes``
            (``validation-mazes-seed-000..127``) or ``warehouse`` (``wfi_warehouse``).
        limit: only the first ``limit`` maps.
    """
    require_pogema()
    if kind == "warehouse":
        return {"wfi_warehouse": "\n".join(WFI_WAREHOUSE_ROWS)}
    seeds = range(BENCHMARK_SIZE if limit is None else min(limit, BENCHMARK_SIZE))
    if kind == "random":
        rnd = importlib.import_module("pogema_toolbox.generators.random_generator")
        return {f"validation-random-seed-{s:03d}": rnd.generate_map(rnd.MapRangeSettings().sample(s)) for s in seeds}
    if kind == "mazes":
        mz = importlib.import_module("pogema_toolbox.generators.maze_generator")
        sizes = mz.MazeRangeSettings(**MAZE_SIZES)
        return {f"validation-mazes-seed-{s:03d}": mz.MazeGenerator.generate_maze(**sizes.sample(s)) for s in seeds}
    raise ValueError(f"unknown POGEMA set {kind!r}; known: {', '.join(BENCHMARK_AGENTS)}")


def benchmark_configs(kind: str, num_agents: int, limit: int | None = None) -> list[Any]:
    """The ``GridConfig`` of every instance of one benchmark set and team size (as its experiments
    file grids them: random and mazes, 128 maps at seed 0; warehouse, one map at seeds 0..127).

    Args:
        kind: ``random``, ``mazes`` or ``warehouse``.
        num_agents: the team size.
        limit: only the first ``limit`` instances.
    """
    pogema = require_pogema()
    maps = benchmark_maps(kind, limit)
    seeds = range(BENCHMARK_SIZE if limit is None else min(limit, BENCHMARK_SIZE)) if kind == "warehouse" else [0]
    return [pogema.GridConfig(map=text, map_name=name, seed=seed, num_agents=num_agents,
                              max_episode_steps=MAX_EPISODE_STEPS, on_target="finish")
            for name, text in maps.items() for seed in seeds]


def export_set(kind: str, num_agents: int, out_dir: str | Path, limit: int | None = None) -> Path:
    """Write one benchmark set as an llmdr instance-set JSON (``pogema_{kind}_{n}agents.json``).

    Args:
        kind: ``random``, ``mazes`` or ``warehouse``.
        num_agents: the team size.
        out_dir: the folder (created).
        limit: only the first ``limit`` instances.

    Returns:
        The file. Each instance records its POGEMA ``map_name`` and ``seed``.
    """
    name = f"pogema_{kind}_{num_agents}agents"
    instances = []
    for gc in benchmark_configs(kind, num_agents, limit):
        inst = instance_from_config(gc, name=f"{gc.map_name}:seed{gc.seed}")
        instances.append({"grid": inst.grid.to_rows(), "starts": inst.starts.tolist(), "goals": inst.goals.tolist(),
                          "pogema": {"map_name": gc.map_name, "seed": gc.seed}})
    doc = {"name": name, "num_agents": num_agents, "max_steps": MAX_EPISODE_STEPS, "semantics": "pogema",
           "source": "pogema-toolbox 0.1.1 generators, POGEMA 1.4.0 start/target generation", "instances": instances}
    path = Path(out_dir) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, separators=(",", ":")))
    return path
