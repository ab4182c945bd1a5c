"""A memoryless local policy: per-agent windows in, one batched network call, probabilities out.

The network itself is a backend callable (onnxruntime for inference, torch during
training), so observation building, priority tracking, output checks and the action
order mapping are written once.

The backend maps each agent's window on its own (a batch of independent rows), so an agent
whose window equals one already evaluated needs no new evaluation: :class:`LocalPolicy` runs the
backend only on the windows its :class:`~llmdr.learned.window_memo.WindowMemo` has not seen in the
episode (``memo=False``: every row, every call).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from llmdr.distances import distance_table
from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.expert import StepPriorities
from llmdr.learned.window_memo import WindowMemo
from llmdr.native import native
from llmdr.observations import Float32Array, ObservationBuilder, ObservationSpec
from llmdr.policies import softmax
from llmdr.types import NUM_ACTIONS, Action, BoolArray, FloatArray

Backend = Callable[[Float32Array], np.ndarray]  # (N, C, S, S) float32 -> (N, 5)
ACTION_NAMES = tuple(a.name.lower() for a in Action)  # stay, up, down, left, right


def action_permutation(order: Sequence[str]) -> np.ndarray:
    """Column index, in a model's output, of each ``Action``.

    Args:
        order: the model's action names, e.g. ``("up", "down", "left", "right", "stay")`` (DCC).

    Returns:
        ``(5,)`` int: ``ours = theirs[:, perm]``.
    """
    names = [o.strip().lower() for o in order]
    if sorted(names) != sorted(ACTION_NAMES):
        raise PolicyError(f"action order must name each of {', '.join(ACTION_NAMES)} once, got {list(order)}")
    return np.array([names.index(a) for a in ACTION_NAMES], dtype=np.int64)


def seeded_uniform(seed: int, step: int, shape: tuple[int, ...]) -> FloatArray:
    """``numpy.random.default_rng((seed, step)).uniform(1e-12, 1.0, shape)``: drawn by the compiled twin of
    NumPy's SeedSequence and PCG64 when built (the same values bit for bit, without a Python Generator per
    call; ``LLMDR_NOISE=python``, or a seed or step outside ``[0, 2**32)``, takes NumPy's)."""
    module = native("LLMDR_NOISE")
    if module is None or not (0 <= seed < 2**32 and 0 <= step < 2**32):
        return np.random.default_rng((seed, step)).uniform(1e-12, 1.0, shape)
    out = np.empty(shape)
    module.seeded_uniform(int(seed), int(step), 1e-12, 1.0, out)
    return out


def check_output(out: np.ndarray, num_agents: int, step: int, who: str) -> np.ndarray:
    """Raise :class:`PolicyError` unless ``out`` is finite with shape ``(num_agents, 5)``."""
    out = np.asarray(out)
    if out.shape != (num_agents, NUM_ACTIONS):
        raise PolicyError(f"{who}: step {step}: output has shape {out.shape}, expected ({num_agents}, {NUM_ACTIONS})")
    if not np.isfinite(out).all():
        bad = np.nonzero(~np.isfinite(out).all(axis=1))[0]
        raise PolicyError(f"{who}: step {step}: output is NaN or infinite for agents {bad[:8].tolist()}")
    return out


SEEN_TRIAL = 4  # calls (after an episode's first) over which the lookup of windows by their bytes is tried
SEEN_RATE = 0.2  # it stays on when it found at least this share of the windows it was asked for: a found window
# saves a network row (about 6 us here); hashing, looking up and storing a window costs about a fifth of that


class SeenTrial:
    """Whether an episode looks windows up by their bytes: on for its first calls, then only while the lookups
    found at least :data:`SEEN_RATE` of the windows asked for (equal windows at other cells or of other agents
    are common in small teams on regular maps, rare in large ones, where storing every window costs more than
    it saves)."""

    def __init__(self) -> None:
        self.on = True
        self.calls = 0
        self.asked = 0
        self.found = 0

    def count(self, asked: int, found: int) -> None:
        """One call's windows asked for and found; decides once the trial is over."""
        self.calls += 1
        if self.calls == 1:
            return  # the episode's first call: nothing can be found yet
        self.asked += asked
        self.found += found
        if self.calls == SEEN_TRIAL + 1:
            self.on = self.found >= SEEN_RATE * self.asked


class LocalPolicy:
    """A :class:`llmdr.policies.Policy` around a per-agent network.

    Args:
        backend: ``(N, C, S, S)`` float32 observations -> ``(N, 5)`` scores.
        spec: the observation the backend expects.
        name: the policy's name in results.
        output: ``logits`` (softmax applied) or ``probs`` (used as they are).
        action_order: the backend's output order (default: ``Action`` order).
        seed: seed of the priority tie-breaks (the ``priority`` channel) and of sampling;
            ``None`` (default) takes the run's seed (:meth:`reseed`; 0 until then).
        temperature: ``0`` returns the network's distribution (the base method's argmax is its
            mode); ``T > 0`` adds Gumbel noise to ``logits / T`` before the softmax, so the argmax
            is a sample from ``softmax(logits / T)``. The noise is a pure function of
            ``(seed, step)``: a look-ahead and its replay draw the same actions.
    """

    def __init__(
        self, backend: Backend, spec: ObservationSpec, name: str = "local", output: str = "logits",
        action_order: Sequence[str] = ACTION_NAMES, seed: int | None = None, temperature: float = 0.0,
        memo: bool = True,
    ) -> None:
        if temperature < 0:
            raise PolicyError(f"{name}: temperature must be >= 0, got {temperature}")
        self.temperature = temperature
        if output not in ("logits", "probs"):
            raise PolicyError(f"{name}: output must be 'logits' or 'probs', got {output!r}")
        self.backend = backend
        self.spec = spec
        self.name = name
        self.output = output
        self.perm = action_permutation(action_order)
        self._identity = bool((self.perm == np.arange(NUM_ACTIONS)).all())
        self.seed = 0 if seed is None else int(seed)
        self.seed_fixed = seed is not None
        self.builder = ObservationBuilder(spec)
        self._uses_priority = "priority" in spec.channels
        self._priorities: StepPriorities | None = None
        self.memo = memo
        self._windows = WindowMemo(NUM_ACTIONS)  # by window bytes (probs)
        self._known = WindowMemo(NUM_ACTIONS)  # by what a window is made of (action_probs, compiled)
        self._seen = SeenTrial()  # whether action_probs looks windows up by their bytes too, this episode

    def reseed(self, seed: int) -> None:
        """Take the run's seed (priority tie-breaks and sampling), unless one was given to the constructor."""
        if not self.seed_fixed:
            self.seed = int(seed)

    def reset(self, instance: Instance) -> None:
        """Start an episode: the observation reads the goals' distance fields off the shared table (the cache)."""
        self.builder.reset(instance.grid, instance.goals, distance_table(instance.grid, instance.goals))
        self._priorities = StepPriorities(instance.num_agents, self.seed)
        self._windows.clear()
        self._known.clear()
        self._seen = SeenTrial()

    def _view(self, env: Env) -> tuple[FloatArray | None, BoolArray | None]:
        """The priorities (when observed) and the agents others see (``None``: all) of the current state."""
        if self._priorities is None:
            raise PolicyError(f"{self.name}: action_probs called before reset")
        prio = self._priorities.at(env) if self._uses_priority else None
        on_map = env.active
        return prio, None if on_map.all() else on_map

    def observe(self, env: Env) -> Float32Array:
        """``(num_agents, C, S, S)`` observations of the current state."""
        prio, visible = self._view(env)
        return self.builder.observe(env.positions, prio, visible)

    def action_probs(self, env: Env) -> FloatArray:
        """``(num_agents, 5)`` action probabilities in ``Action`` order.

        With the memo and the compiled observation, an agent whose window is made of what it was made of at an
        earlier call of the episode (the agent, its cell, the agents in view, their flags) gets that call's output
        without its window being built, and a window equal to one evaluated before gets its output
        (:meth:`~llmdr.observations.ObservationBuilder.observe_known`), the latter while it pays
        (:class:`SeenTrial`; the outputs are the same either way)."""
        prio, visible = self._view(env)
        if self.memo:
            b = self.builder
            seen = self._windows.index(b.window_bytes) if self._seen.on else None
            found = b.observe_known(env.positions, prio, visible, self._known.index(b.key_bytes), seen)
            if found is not None:
                raw = found.raw
                if len(found.window_agents):
                    fresh = np.asarray(self._backend(found.windows, env.step_count), dtype=np.float64)
                    raw[found.window_agents] = fresh
                    if seen is not None:
                        self._windows.put(found.windows.reshape(len(fresh), -1).view(np.uint8), found.window_hashes, fresh)
                if len(found.agents):
                    self._known.put(found.keys, found.key_hashes, raw[found.agents])
                if seen is not None:
                    self._seen.count(len(found.agents), len(found.agents) - len(found.window_agents))
                return self._to_probs(raw, env.step_count)
        return self.probs(self.builder.observe(env.positions, prio, visible), env.step_count)

    def skip(self, env: Env) -> bool:
        """A step nobody asks for: only the priorities move on (outputs are a function of the windows,
        the step and the seed, so the next call is the same as after an evaluated step)."""
        if self._priorities is None:
            raise PolicyError(f"{self.name}: skip called before reset")
        if self._uses_priority:
            self._priorities.at(env)
        return True

    def probs(self, obs: Float32Array, step: int) -> FloatArray:
        """Run the backend on observations ``(N, C, S, S)`` taken at ``step``; checked ``(N, 5)`` probabilities.

        Windows evaluated before in the episode reuse their outputs (see the module docstring).
        """
        return self._to_probs(self._evaluate(obs, step), step)

    def _to_probs(self, raw: np.ndarray, step: int) -> FloatArray:
        """The checked ``(N, 5)`` probabilities of the backend's outputs at ``step`` (sampling noise, softmax)."""
        out = np.asarray(raw if self._identity else raw[:, self.perm], dtype=np.float64)  # read only below
        if self.temperature > 0:
            logits = out if self.output == "logits" else np.log(np.maximum(out, 1e-12))
            noise = seeded_uniform(self.seed, step, out.shape)
            np.log(np.negative(np.log(noise, out=noise), out=noise), out=noise)  # log(-log(u)): minus the Gumbel noise
            scaled = logits if self.temperature == 1.0 else logits / self.temperature
            return softmax(np.subtract(scaled, noise, out=noise))
        if self.output == "logits":
            return softmax(out)
        total = out.sum(axis=1, keepdims=True)
        if (out < 0).any() or (total <= 0).any():
            raise PolicyError(f"{self.name}: step {step}: 'probs' output has negative or all-zero rows")
        return np.asarray(out / total)

    def _evaluate(self, obs: Float32Array, step: int) -> np.ndarray:
        """The backend's checked ``(N, 5)`` outputs, only the windows the memo has not seen evaluated."""
        if not self.memo:
            return self._backend(obs, step)
        return self._windows.outputs(obs, lambda rows: self._backend(rows, step))

    def _backend(self, obs: Float32Array, step: int) -> np.ndarray:
        try:
            raw = self.backend(obs)
        except PolicyError:
            raise
        except Exception as exc:  # the backend's own error (onnxruntime, torch): say where it happened
            raise PolicyError(f"{self.name}: step {step}: model failed: {exc}") from exc
        return check_output(raw, len(obs), step, self.name)

    def get_state(self) -> Any:
        return None if self._priorities is None else self._priorities.get_state()

    def set_state(self, state: Any) -> None:
        if state is not None and self._priorities is not None:
            self._priorities.set_state(state)
