"""DHC and DCC networks as llmdr policies (torch at inference: the ``torch`` extra).

Observations follow the original code: the six DHC channels, radius 4, and cells outside the
map padded as free (``outside_is_obstacle=False``). Q-values become probabilities by a
softmax (the argmax is the network's greedy action). The recurrent state (GRU hidden state,
DCC's previous actions) lives behind ``get_state``/``set_state``, so the LLMDR look-ahead
rolls it back together with the environment.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.dcc import DCC_ACTIONS, DccNet, dcc_config_from_state
from llmdr.learned.dhc import DhcNet, dhc_config_from_state
from llmdr.learned.local_policy import ACTION_NAMES, action_permutation, check_output
from llmdr.learned.net_policy import NetPolicy as BaseNetPolicy
from llmdr.learned.net_policy import NetState  # noqa: F401 (re-exported)
from llmdr.observations import DHC_CHANNELS, ObservationBuilder, ObservationSpec
from llmdr.policies import softmax
from llmdr.types import ACTION_DELTAS, FloatArray, IntArray


@dataclass(frozen=True)
class RecurrentState:
    """What a recurrent team policy carries between steps."""

    step: int
    hidden: torch.Tensor | None  # (N, hidden_dim)
    last_actions: IntArray  # (N,) previous action in the network's order, -1 before the first step
    positions: IntArray  # (N, 2) where the agents were when it was taken
    probs: FloatArray | None  # (N, 5) the answer given at ``step`` (repeated calls return it)


class TeamPolicy:
    """A DHC or DCC network driving the whole team.

    Args:
        net: a :class:`DhcNet` or :class:`DccNet`.
        name: the policy's name.
        outside_is_obstacle: pad beyond the map edge as obstacles (the originals: ``False``).
        threads: torch intra-op threads, set process-wide (``None`` leaves torch's setting); one
            thread avoids thread-pool spinning on small per-step batches.
    """

    def __init__(self, net: DhcNet | DccNet, name: str, outside_is_obstacle: bool = False, threads: int | None = 1) -> None:
        if threads is not None:
            torch.set_num_threads(threads)
        self.net = net.eval()
        self.name = name
        self.is_dcc = isinstance(net, DccNet)
        order = DCC_ACTIONS if self.is_dcc else ACTION_NAMES
        self.perm = action_permutation(order)
        self._to_net = np.array([list(order).index(a) for a in ACTION_NAMES], dtype=np.int64)  # ours -> theirs
        self.spec = ObservationSpec(net.config.radius, DHC_CHANNELS[: net.config.in_channels], outside_is_obstacle)
        self.builder = ObservationBuilder(self.spec)
        self.state: RecurrentState | None = None

    def reset(self, instance: Instance) -> None:
        self.builder.reset(instance.grid, instance.goals)  # the goals' shared distance table, read as stored
        n = instance.num_agents
        self.state = RecurrentState(-1, None, np.full(n, -1, np.int64), np.array(instance.starts), None)

    def _last_actions(self, env: Env) -> torch.Tensor:
        """One-hot previous actions in DCC order: the move actually made, else the action chosen."""
        assert self.state is not None
        last = self.state.last_actions.copy()
        delta = env.positions - self.state.positions
        moved = np.abs(delta).sum(axis=1) == 1
        if moved.any():
            ours = np.argmax((ACTION_DELTAS[None, :, :] == delta[moved, None, :]).all(axis=2), axis=1)
            last[moved] = self._to_net[ours]
        onehot = np.zeros((env.num_agents, 5), np.float32)
        onehot[last >= 0, last[last >= 0]] = 1.0
        return torch.from_numpy(onehot)

    def action_probs(self, env: Env) -> FloatArray:
        if self.state is None:
            raise PolicyError(f"{self.name}: action_probs called before reset")
        if self.state.step == env.step_count and self.state.probs is not None and np.array_equal(self.state.positions, env.positions):
            return self.state.probs
        obs = torch.from_numpy(self.builder.observe(env.positions))
        pos = torch.from_numpy(env.positions)
        with torch.no_grad():
            if isinstance(self.net, DccNet):
                q, hidden = self.net.team_step(obs, self._last_actions(env), pos, self.state.hidden)
            else:
                q, hidden = self.net.team_step(obs, pos, self.state.hidden)
        raw = check_output(q.numpy(), env.num_agents, env.step_count, self.name)
        probs = softmax(raw[:, self.perm].astype(np.float64))
        chosen = self._to_net[np.argmax(probs, axis=1)]
        self.state = RecurrentState(env.step_count, hidden, chosen, env.positions.copy(), probs)
        return probs

    def get_state(self) -> Any:
        return self.state

    def set_state(self, state: Any) -> None:
        self.state = state  # immutable: tensors are never modified in place


def read_state_dict(path: str | Path, nested: tuple[tuple[str, ...], ...] = ()) -> dict[str, torch.Tensor]:
    """A state dict from a checkpoint: a plain state dict, ``{"model"|"state_dict"|"network": ...}``,
    or a tuple whose first item is one (DHC saves ``(state_dict, step)``); ``module.`` prefixes dropped.

    Args:
        path: the checkpoint.
        nested: key paths tried first, e.g. ``(("policy", "target_policy"),)`` for SACHA's
            ``{"policy": {"target_policy": state_dict, ...}, "critic": ...}``.
    """
    p = Path(path)
    if not p.is_file():
        raise PolicyError(f"checkpoint not found: {p}")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise PolicyError(f"cannot read checkpoint {p}: {exc}") from exc
    if isinstance(obj, (tuple, list)) and obj:
        obj = obj[0]
    obj = _nested_item(obj, nested)
    if isinstance(obj, dict):
        for key in ("model", "state_dict", "network"):
            if isinstance(obj.get(key), dict):
                obj = obj[key]
                break
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise PolicyError(f"{p}: not a state dict (got {type(obj).__name__})")
    return {k.removeprefix("module."): v for k, v in obj.items()}


def _nested_item(obj: Any, nested: tuple[tuple[str, ...], ...]) -> Any:
    """The first of the ``nested`` key paths present in ``obj`` (``obj`` itself when none is)."""
    for keys in nested:
        item = obj
        for key in keys:
            item = item.get(key) if isinstance(item, dict) else None
        if isinstance(item, dict):
            return item
    return obj


def load_strict(net: torch.nn.Module, state: dict[str, torch.Tensor], where: str) -> None:
    """``load_state_dict(strict=True)`` with an error that names missing, unexpected and mis-shaped keys."""
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in own.items() if k in state and state[k].shape != v.shape]
    if missing or unexpected or shapes:
        raise PolicyError(f"{where}: checkpoint does not match the architecture; missing {missing[:6]}, "
                          f"unexpected {unexpected[:6]}, shape mismatches {shapes[:6]}")
    net.load_state_dict(state, strict=True)


def build_net(kind: str, state: dict[str, torch.Tensor], where: str) -> DhcNet | DccNet:
    """The network of ``kind`` (``dhc`` / ``dcc``) sized from ``state`` and loaded strictly."""
    try:
        net: DhcNet | DccNet = DhcNet(dhc_config_from_state(state)) if kind == "dhc" else DccNet(dcc_config_from_state(state))
    except KeyError as exc:
        raise PolicyError(f"{where}: not a {kind.upper()} checkpoint (no key {exc})") from exc
    load_strict(net, state, where)
    return net


def load_torch_policy(kind: str, path: str | Path, outside_is_obstacle: bool = False) -> TeamPolicy:
    """``--policy dhc:CKPT`` / ``dcc:CKPT``: a checkpoint of the published code (or of ``llmdr train --arch``)."""
    if kind not in ("dhc", "dcc"):
        raise PolicyError(f"unknown torch policy kind {kind!r}; expected dhc or dcc")
    net = build_net(kind, read_state_dict(path), str(path))
    return TeamPolicy(net, f"{kind}:{Path(path).name}", outside_is_obstacle)


class NetPolicy(BaseNetPolicy):
    """:class:`~llmdr.learned.net_policy.NetPolicy` for torch networks: steps run under ``torch.no_grad``.

    Args:
        name: the policy's name.
        action_order: the network's action names, e.g. ``("up", "down", "left", "right", "stay")``.
        threads: torch intra-op threads, set process-wide (``None`` leaves torch's setting).
    """

    def __init__(self, name: str, action_order: tuple[str, ...], threads: int | None = 1) -> None:
        if threads is not None:
            torch.set_num_threads(threads)
        super().__init__(name, action_order)

    def action_probs(self, env: Env) -> FloatArray:
        with torch.no_grad():
            return super().action_probs(env)


def one_hot_previous(previous: IntArray) -> torch.Tensor:
    """``(N, 5)`` float one-hot of previous actions (``-1`` -> zeros)."""
    out = torch.zeros((len(previous), 5), dtype=torch.float32)
    known = torch.from_numpy(previous >= 0)
    out[known, torch.from_numpy(previous[previous >= 0])] = 1.0
    return out
