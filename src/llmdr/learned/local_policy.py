"""A memoryless local policy: per-agent windows in, one batched network call, probabilities out.

The network itself is a backend callable (onnxruntime for inference, torch during
training), so observation building, priority tracking, output checks and the action
order mapping are written once.

The backend maps each agent's window on its own (a batch of independent rows), so an agent
whose window equals one already evaluated needs no new evaluation. :class:`LocalPolicy` keeps
the windows and outputs of the last :data:`MEMO_STEPS` steps evaluated (at most
:data:`MEMO_BYTES` of windows) and runs the backend only on the rows that differ from those of
the same step, or, for a step not seen yet, of the latest step: LLMDR's look-ahead is rolled back
when it finds a deadlock, and during the resolution that follows most agents see what they saw
in the look-ahead; and an agent parked on its goal sees the same window step after step
(``memo=False``: every row, every call).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from llmdr.distances import distance_fields
from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.expert import StepPriorities
from llmdr.native import native
from llmdr.observations import Float32Array, ObservationBuilder, ObservationSpec
from llmdr.policies import softmax
from llmdr.types import NUM_ACTIONS, Action, FloatArray

Backend = Callable[[Float32Array], np.ndarray]  # (N, C, S, S) float32 -> (N, 5)
MEMO_STEPS = 20  # steps whose windows and outputs are kept for reuse (a look-ahead is 16 steps)
MEMO_BYTES = 64 * 2**20  # and at most this many bytes of windows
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


def rows_differ(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(len(a),)`` bool: the rows of two arrays of one shape and dtype that differ in any byte (the
    memo reuses an output only for a bit-identical window). Compiled when built; ``LLMDR_NOISE=python``
    compares the rows' bytes with NumPy."""
    if a.shape != b.shape or a.dtype != b.dtype:
        raise ValueError(f"rows_differ: {a.shape} {a.dtype} against {b.shape} {b.dtype}")
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    module = native("LLMDR_NOISE")
    if module is None or not a.size:
        flat = len(a), -1
        return np.asarray((a.reshape(flat).view(np.uint8) != b.reshape(flat).view(np.uint8)).any(axis=1))
    out = np.empty(len(a), dtype=bool)
    module.rows_differ(a, b, out)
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
        self.seed = 0 if seed is None else int(seed)
        self.seed_fixed = seed is not None
        self.builder = ObservationBuilder(spec)
        self._uses_priority = "priority" in spec.channels
        self._priorities: StepPriorities | None = None
        self.memo = memo
        self._memo: dict[int, tuple[Float32Array, np.ndarray]] = {}  # step -> (windows, raw outputs)

    def reseed(self, seed: int) -> None:
        """Take the run's seed (priority tie-breaks and sampling), unless one was given to the constructor."""
        if not self.seed_fixed:
            self.seed = int(seed)

    def reset(self, instance: Instance) -> None:
        """Precompute the episode's observation maps (distance fields come from the cache)."""
        fields = distance_fields(instance.grid, [tuple(g) for g in instance.goals.tolist()])
        self.builder.reset(instance.grid, instance.goals, fields)
        self._priorities = StepPriorities(instance.num_agents, self.seed)
        self._memo = {}

    def observe(self, env: Env) -> Float32Array:
        """``(num_agents, C, S, S)`` observations of the current state."""
        if self._priorities is None:
            raise PolicyError(f"{self.name}: action_probs called before reset")
        prio = self._priorities.at(env) if self._uses_priority else None
        on_map = env.active
        return self.builder.observe(env.positions, prio, None if on_map.all() else on_map)

    def action_probs(self, env: Env) -> FloatArray:
        """``(num_agents, 5)`` action probabilities in ``Action`` order."""
        return self.probs(self.observe(env), env.step_count)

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

        Rows equal to the windows evaluated at ``step`` before reuse their outputs (see the module docstring).
        """
        raw = self._evaluate(obs, step)
        out = raw[:, self.perm].astype(np.float64)
        if self.temperature > 0:
            logits = out if self.output == "logits" else np.log(np.maximum(out, 1e-12))
            gumbel = -np.log(-np.log(seeded_uniform(self.seed, step, out.shape)))
            return softmax(logits / self.temperature + gumbel)
        if self.output == "logits":
            return softmax(out)
        total = out.sum(axis=1, keepdims=True)
        if (out < 0).any() or (total <= 0).any():
            raise PolicyError(f"{self.name}: step {step}: 'probs' output has negative or all-zero rows")
        return np.asarray(out / total)

    def _evaluate(self, obs: Float32Array, step: int) -> np.ndarray:
        """The backend's checked ``(N, 5)`` outputs, only the rows not in the memo of ``step`` evaluated."""
        known = self._memo.get(step) if self.memo else None
        if known is None and self.memo and self._memo:  # no window of this step yet: the latest step's (parked agents' are the same)
            known = self._memo[next(reversed(self._memo))]
        if known is not None and known[0].shape == obs.shape:
            fresh = rows_differ(known[0], obs)
            raw = known[1].copy()
            if fresh.any():
                raw[fresh] = self._backend(obs[fresh], step)
        else:
            raw = self._backend(obs, step)
        if self.memo:
            self._remember(step, obs, raw)
        return raw

    def _backend(self, obs: Float32Array, step: int) -> np.ndarray:
        try:
            raw = self.backend(obs)
        except PolicyError:
            raise
        except Exception as exc:  # the backend's own error (onnxruntime, torch): say where it happened
            raise PolicyError(f"{self.name}: step {step}: model failed: {exc}") from exc
        return check_output(raw, len(obs), step, self.name)

    def _remember(self, step: int, obs: Float32Array, raw: np.ndarray) -> None:
        """Keep the windows and outputs of ``step`` (the newest), within :data:`MEMO_STEPS` and :data:`MEMO_BYTES`."""
        self._memo.pop(step, None)
        self._memo[step] = (obs, raw)
        while len(self._memo) > MEMO_STEPS or (len(self._memo) > 1 and sum(o.nbytes for o, _ in self._memo.values()) > MEMO_BYTES):
            del self._memo[next(iter(self._memo))]

    def get_state(self) -> Any:
        return None if self._priorities is None else self._priorities.get_state()

    def set_state(self, state: Any) -> None:
        if state is not None and self._priorities is not None:
            self._priorities.set_state(state)
