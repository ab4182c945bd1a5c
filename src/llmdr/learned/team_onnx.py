"""Team networks (DHC, DCC, PRIMAL, SACHA, EPH) as step policies, run by onnxruntime without torch.

An exported team model (see :mod:`llmdr.learned.team_export`) is one step of the whole team: its
inputs are the per-step arrays of :class:`~llmdr.learned.team_obs.TeamArch` (``obs``, ``positions``,
...) followed by the recurrent state (``hidden``, or PRIMAL's ``h`` and ``c``, each ``(N, size)``,
zeros at the start); its outputs are ``scores`` ``(N, 5)`` in the network's action order
(``llmdr.actions`` metadata) and the next state, named ``next_<state>``. :class:`StepPolicy` carries
that state in its snapshot, so LLMDR's look-ahead rolls it back with the environment.

Plain names (``--policy dhc``, ``primal``, ...) load llmdr's own weights, shipped as
``llmdr/data/<arch>.onnx`` when a training run has put them there (:func:`shipped_team_policy`);
they are labelled as weights trained by llmdr's imitation learning, never as the authors'.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.distances import distance_fields, neighbour_table
from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.eph_tricks import EphTricks, EphWorld, eph_actions, promote
from llmdr.learned.net_policy import NetPolicy
from llmdr.learned.team_obs import SACHA_HEURISTICS, TEAM_ARCHS, TeamArch, TeamInputs
from llmdr.policies import Policy, softmax
from llmdr.types import FloatArray, IntArray

State = tuple[np.ndarray, ...]
Runner = Callable[[dict[str, np.ndarray], State], tuple[np.ndarray, State]]


@dataclass(frozen=True)
class StepMemory:
    """What a :class:`StepPolicy` carries between steps (never modified in place)."""

    state: State  # each (N, size): the network's recurrent state
    history: IntArray  # (N, 4, 2) positions, most recent first (-1 before the episode): EPH's escape


class StepPolicy(NetPolicy):
    """A team network given as a step function ``runner(inputs, state) -> (scores, next state)``.

    Args:
        name: the policy's name.
        arch: the architecture (inputs, state names, action order).
        inputs: builds the per-step inputs.
        runner: one network step (onnxruntime, or a torch module while training).
        state_sizes: the size of each state array (``(N, size)``).
        tricks: EPH's inference tricks (``None`` or all off: the network alone).
        memory: carry the state between steps (``False``: zeros at every step, as SACHA's published evaluation).
    """

    def __init__(self, name: str, arch: TeamArch, inputs: TeamInputs, runner: Runner, state_sizes: tuple[int, ...],
                 tricks: EphTricks | None = None, memory: bool = True) -> None:
        super().__init__(name, arch.actions)
        self.arch, self.inputs, self.runner, self.state_sizes = arch, inputs, runner, state_sizes
        self.tricks, self.memory = tricks or EphTricks(), memory
        self.world: EphWorld | None = None
        self.last_feed: dict[str, np.ndarray] = {}

    def prepare(self, instance: Instance) -> None:
        self.inputs.reset(instance)
        if self.tricks.any:
            fields = distance_fields(instance.grid, [tuple(g) for g in instance.goals.tolist()])
            self.world = EphWorld(neighbour_table(instance.grid), instance.grid.width, np.asarray(instance.goals), fields)

    def zeros(self, n: int) -> State:
        """The state before the first step."""
        return tuple(np.zeros((n, size), dtype=np.float32) for size in self.state_sizes)

    def initial_memory(self, instance: Instance) -> Any:
        return StepMemory(self.zeros(instance.num_agents), np.full((instance.num_agents, 4, 2), -1, np.int64))

    def decide(self, env: Env, memory: Any, previous: IntArray) -> tuple[np.ndarray, Any]:
        feed = self.inputs.build(env.positions, previous)
        self.last_feed = feed
        scores, state = self.runner(feed, memory.state)
        history = np.concatenate((env.positions[:, None, :], memory.history[:, :3]), axis=1)
        return scores, StepMemory(state if self.memory else memory.state, history)

    def to_probs(self, scores: FloatArray, env: Env, memory: Any) -> FloatArray:
        probs = softmax(scores)
        if not self.tricks.any or self.world is None:
            return probs
        return promote(probs, eph_actions(scores, env.positions, memory.history, self.world, self.tricks))


class OrtRunner:
    """One step of an exported team model in onnxruntime (a :data:`Runner`).

    Args:
        path: the ``.onnx`` file.
        threads: intra-op threads.
    """

    def __init__(self, path: Path, threads: int = 1) -> None:
        from llmdr.learned.onnx_policy import _session

        self.session = _session(path, threads)
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]

    def __call__(self, feed: dict[str, np.ndarray], state: State) -> tuple[np.ndarray, State]:
        names = self.input_names[len(self.input_names) - len(state):]
        used = {k: v for k, v in feed.items() if k in self.input_names}
        out = self.session.run(self.output_names, {**used, **dict(zip(names, state))})
        return np.asarray(out[0]), tuple(np.asarray(o) for o in out[1:])


def _meta_int(meta: dict[str, str], key: str, path: Path) -> int:
    try:
        return int(meta[key])
    except (KeyError, ValueError) as exc:
        raise PolicyError(f"{path}: not an llmdr team model (metadata {key!r}: {meta.get(key)!r})") from exc


def load_team_onnx(path: str | Path, name: str | None = None, tricks: EphTricks | None = None, memory: bool | None = None,
                   threads: int = 1, expect: str | None = None) -> StepPolicy:
    """A team model exported by :func:`~llmdr.learned.team_export.export_team_onnx` as a policy.

    Args:
        path: the ``.onnx`` file.
        name: the policy's name (default ``<arch>:<file name>``).
        tricks: EPH's inference tricks (EPH models only).
        memory: carry the recurrent state (``False``: zeros every step); ``None``: as the model was trained
            (``llmdr.memory`` metadata, default 1).
        threads: onnxruntime threads.
        expect: the architecture the caller asked for; a model of another one is refused.
    """
    p = Path(path)
    if not p.is_file():
        raise PolicyError(f"ONNX model not found: {p}")
    runner = OrtRunner(p, threads)
    meta = runner.metadata
    arch = TEAM_ARCHS.get(meta.get("llmdr.arch", ""))
    if arch is None:
        raise PolicyError(f"{p}: not an llmdr team model (llmdr.arch metadata {meta.get('llmdr.arch')!r}; "
                          f"expected one of {', '.join(TEAM_ARCHS)})")
    if expect is not None and arch.name != expect:
        raise PolicyError(f"{p}: a {arch.name} model, asked for as {expect}")
    if tricks is not None and tricks.any and arch.name != "eph":
        raise PolicyError(f"{p}: EPH's tricks apply to EPH models only, this is {arch.name}")
    expected = [*arch.inputs, *arch.states]  # the exporter drops an input the graph does not read (SACHA's positions without communication)
    if runner.input_names[-len(arch.states):] != list(arch.states) or not set(runner.input_names) <= set(expected):
        raise PolicyError(f"{p}: inputs {runner.input_names}, expected {expected} for {arch.name}")
    sizes = tuple(_meta_int(meta, f"llmdr.state.{s}", p) for s in arch.states)
    heuristic = meta.get("llmdr.sacha.heuristic", "map")  # files exported before the option: the published scaling
    if heuristic not in SACHA_HEURISTICS:
        raise PolicyError(f"{p}: llmdr.sacha.heuristic {heuristic!r}, expected one of {SACHA_HEURISTICS}")
    inputs = TeamInputs(arch, _meta_int(meta, "llmdr.radius", p), int(meta.get("llmdr.k_obs", 3)), heuristic)
    carry = memory if memory is not None else meta.get("llmdr.memory", "1") != "0"
    return StepPolicy(name or f"{arch.name}:{p.name}", arch, inputs, runner, sizes, tricks, carry)


def shipped_team_path(arch: str) -> Path:
    """Where llmdr's own weights for ``arch`` are installed: ``llmdr/data/<arch>.onnx``."""
    return Path(str(resources.files("llmdr") / "data" / f"{arch}.onnx"))


# Per-round work sized so that a round of each takes about 6-9 minutes of one CPU core (rollout and gradient-step
# costs: python benchmarks/train_all.py --speed, 32 agents) and the default 45-minute budget holds 4-6 rounds.
# DHC and SACHA at lr 5e-4: at the default 2e-3 a smoke comparison (6 episodes, 6 epochs, published sizes) left
# their loss near log 5 (1.49, 1.60) where 5e-4 reached 0.56 and 1.10; DCC learns faster at 2e-3. EPH at 2e-3 on the
# full budget stalled at loss 1.16 (accuracy 0.65, no agent reaching its goal) where 5e-4 reached 0.14 (0.935) in one round;
# PRIMAL at 2e-3 with 250 gradient steps stopped at loss 1.08, at 5e-4 with 800 steps on less data at 0.66.
TRAIN_FLAGS = {
    "dhc": "--lr 5e-4 --episodes 40 --team-batches 200 --val-per-setting 2",
    "dcc": "--episodes 60 --team-batches 400 --val-per-setting 2",
    "eph": "--lr 5e-4 --episodes 50 --team-batches 250 --val-per-setting 2",
    "primal": "--lr 5e-4 --episodes 12 --team-batches 400 --val-per-setting 2",
    "sacha": "--lr 5e-4 --width 64 --episodes 30 --team-batches 300 --val-per-setting 2",
}


def train_command(arch: str) -> str:
    """The command that trains ``arch`` by imitation (within about an hour of CPU) and installs its weights."""
    return f"llmdr train --arch {arch} --out runs/train-{arch} {TRAIN_FLAGS.get(arch, '')} --ship".replace("  ", " ")


def honest_name(arch: str, tricks: EphTricks | None = None) -> str:
    """The policy name of llmdr's shipped weights: ``DHC architecture, weights trained by llmdr's imitation learning``.

    EPH without its tricks is ``EPH*`` (the network alone, as in the paper's Table 1).
    """
    label = TEAM_ARCHS[arch].label
    if arch == "eph":
        label = "EPH" if tricks is not None and tricks.any else "EPH*"
    return f"{label} architecture, weights trained by llmdr's imitation learning"


def shipped_team_policy(arch: str, tricks: EphTricks | None = None, memory: bool | None = None, threads: int = 1) -> StepPolicy:
    """``--policy dhc`` (``dcc``, ``primal``, ``sacha``, ``eph``): llmdr's own weights for the architecture.

    Raises:
        PolicyError: the weights are not installed; the message names the file and the command that makes it.
    """
    if arch not in TEAM_ARCHS:
        raise PolicyError(f"unknown team architecture {arch!r}; known: {', '.join(TEAM_ARCHS)}")
    path = shipped_team_path(arch)
    if not path.is_file():
        raise PolicyError(
            f"--policy {arch} needs a checkpoint (--policy {arch}:CHECKPOINT) or llmdr's own {arch} weights, "
            f"which are not installed: {path} is missing; make it with: {train_command(arch)}")
    return load_team_onnx(path, honest_name(arch, tricks), tricks, memory, threads, expect=arch)


def action_agreement(reference: Policy, other: Policy, instances: list[Instance]) -> float:
    """The share of (agent, step) pairs where ``other``'s argmax equals ``reference``'s along ``reference``'s episodes.

    Both policies see the same states: ``reference`` drives the environment (its argmax, no shield),
    ``other`` is asked on every step and carries its own state along.
    """
    same = total = 0
    for inst in instances:
        env = Env(inst)
        reference.reset(inst)
        other.reset(inst)
        while env.step_count < inst.max_steps and not env.done():
            want = np.argmax(reference.action_probs(env), axis=1)
            got = np.argmax(other.action_probs(env), axis=1)
            same += int((want == got).sum())
            total += len(want)
            env.step(want)
    return same / max(1, total)
