"""PRIMAL (Sartoretti et al., RA-L 2019): the conv + LSTM actor-critic, its observation and its TF1 weights.

Written from the paper and the layout of the published ``ACNet.py`` (TensorFlow 1): a
``(4, 10, 10)`` local view (own and other agents' positions, own goal, other visible agents'
goals, obstacles) goes through two blocks of three 3x3 "same" convolutions (128 then 256
channels, ReLU) each followed by 2x2 max pooling, then a 2x2 "valid" convolution to
``512 - 12`` features; the goal vector ``(dx, dy, |d|)`` through a 12-unit layer; both
concatenated (512), two fully connected layers with a residual connection, a 512-unit LSTM,
then the policy (5 logits, no bias), value, blocking and on-goal heads (no bias).

PRIMAL's weights are a TensorFlow checkpoint; :func:`convert_tf_checkpoint` reads one (the
``tf`` extra) into the torch layout below, whose names are the variables of ``ACNet._build_net``.
TF variable (scope ``global/qvalues/``) -> torch key, shapes with the published sizes::

    Conv, Conv_1, Conv_2 /weights,biases     -> conv1, conv1a, conv1b .{weight,bias}  (128, 4|128, 3, 3), (128,)
    Conv_3, Conv_4, Conv_5 /weights,biases   -> conv2, conv2a, conv2b .{weight,bias}  (256, 128|256, 3, 3), (256,)
    Conv_6/weights,biases                    -> conv3.{weight,bias}        (500, 256, 2, 2), (500,)
    fully_connected/weights,biases           -> goal_layer.{weight,bias}   (12, 3), (12,)
    fully_connected_1, _2 /weights,biases    -> h1, h2 .{weight,bias}      (512, 512), (512,)
    rnn/basic_lstm_cell/kernel,bias          -> lstm.{weight_ih,weight_hh,bias_ih,bias_hh}  (2048, 512), (2048, 512), (2048,), (2048,)
    fully_connected_3/weights                -> policy_layer.weight        (5, 512)
    fully_connected_4, _5, _6 /weights       -> value, blocking, on_goal .weight  (1, 512)

TF stores convolutions as ``HWIO`` and dense layers as ``(in, out)``; the LSTM kernel is
``(in + hidden, 4 * hidden)`` with gates ``i, j, f, o`` and a forget bias of 1 added at run
time, torch's ``LSTMCell`` has gates ``i, f, g, o`` (the converter reorders and folds the
forget bias into ``bias_ih``).

PRIMAL's action order is stay, right, down, left, up in ``(row, col)`` (its ``dirDict``:
``1: (0, 1)``, ``2: (1, 0)``, ``3: (0, -1)``, ``4: (-1, 0)``), :data:`PRIMAL_ACTIONS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.team_obs import PrimalObservation
from llmdr.learned.torch_policy import NetPolicy, load_strict, read_state_dict
from llmdr.types import IntArray

PRIMAL_ACTIONS = ("stay", "right", "down", "left", "up")
TF_SCOPE = "global/qvalues/"


@dataclass(frozen=True)
class PrimalConfig:
    """PRIMAL's sizes (defaults: the published ``ACNet``).

    Attributes:
        view: side of the square local view (10; the agent sits at index ``view // 2``).
        rnn_size: LSTM size (512); the convolutions have ``rnn_size // 4`` and ``// 2`` channels.
        goal_repr: size of the goal-vector layer (12).
    """

    view: int = 10
    rnn_size: int = 512
    goal_repr: int = 12

    def __post_init__(self) -> None:
        if self.view < 4 or self.rnn_size <= self.goal_repr or self.rnn_size % 4:
            raise ValueError(f"bad PRIMAL sizes: {self}")

    @property
    def pooled(self) -> int:
        """Side after the two poolings and the 2x2 valid convolution."""
        return (self.view // 2) // 2 - 1


class PrimalNet(nn.Module):
    """PRIMAL's actor-critic: ``team_step`` maps views, goal vectors and LSTM state to logits and the new state."""

    def __init__(self, config: PrimalConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or PrimalConfig()
        c1, c2, r = config.rnn_size // 4, config.rnn_size // 2, config.rnn_size
        self.conv1, self.conv1a, self.conv1b = nn.Conv2d(4, c1, 3, 1, 1), nn.Conv2d(c1, c1, 3, 1, 1), nn.Conv2d(c1, c1, 3, 1, 1)
        self.conv2, self.conv2a, self.conv2b = nn.Conv2d(c1, c2, 3, 1, 1), nn.Conv2d(c2, c2, 3, 1, 1), nn.Conv2d(c2, c2, 3, 1, 1)
        self.conv3 = nn.Conv2d(c2, r - config.goal_repr, 2, 1)
        self.goal_layer = nn.Linear(3, config.goal_repr)
        self.h1, self.h2 = nn.Linear(r, r), nn.Linear(r, r)
        self.lstm = nn.LSTMCell(r, r)
        self.policy_layer = nn.Linear(r, 5, bias=False)
        self.value = nn.Linear(r, 1, bias=False)
        self.blocking = nn.Linear(r, 1, bias=False)
        self.on_goal = nn.Linear(r, 1, bias=False)

    def encode(self, view: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """``(N, 4, V, V)`` views and ``(N, 3)`` goal vectors -> ``(N, rnn_size)`` LSTM input."""
        x = view
        for block in ((self.conv1, self.conv1a, self.conv1b), (self.conv2, self.conv2a, self.conv2b)):
            for conv in block:
                x = F.relu(conv(x))
            x = F.max_pool2d(x, 2)
        flat = F.relu(self.conv3(x).flatten(1))
        hidden_input = torch.cat((flat, F.relu(self.goal_layer(goal))), dim=1)
        return F.relu(self.h2(F.relu(self.h1(hidden_input))) + hidden_input)

    def team_step(
        self, view: torch.Tensor, goal: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One step of every agent (each with its own LSTM state).

        Args:
            view: ``(N, 4, V, V)`` local views.
            goal: ``(N, 3)`` goal vectors ``(dx, dy, |d|)``.
            state: ``(h, c)``, each ``(N, rnn_size)``, or ``None`` at the first step.

        Returns:
            ``(N, 5)`` policy logits in :data:`PRIMAL_ACTIONS` order and the new ``(h, c)``.
        """
        h, c = self.lstm(self.encode(view, goal), state)
        return self.policy_layer(h), (h, c)


def primal_config_from_state(state: dict[str, torch.Tensor]) -> PrimalConfig:
    """Sizes read off a PRIMAL state dict (the view side from the pooled size cannot be told apart: 10 or 11)."""
    rnn = state["lstm.weight_hh"].shape[1]
    return PrimalConfig(view=10, rnn_size=rnn, goal_repr=state["goal_layer.weight"].shape[0])


class PrimalPolicy(NetPolicy):
    """A :class:`PrimalNet` driving the whole team; the LSTM state is the policy memory.

    Args:
        net: the network.
        name: the policy's name.
    """

    def __init__(self, net: PrimalNet, name: str = "primal", threads: int | None = 1) -> None:
        super().__init__(name, PRIMAL_ACTIONS, threads)
        self.net = net.eval()
        self.observation = PrimalObservation(net.config.view)

    def prepare(self, instance: Instance) -> None:
        self.observation.reset(instance)

    def decide(self, env: Env, memory: Any, previous: IntArray) -> tuple[np.ndarray, Any]:
        view, goal = self.observation.observe(env.positions)
        logits, state = self.net.team_step(torch.from_numpy(view), torch.from_numpy(goal), memory)
        return logits.numpy(), state


def load_primal(path: str | Path, threads: int | None = 1) -> PrimalPolicy:
    """``--policy primal:CKPT``: a torch state dict in the layout above (e.g. from :func:`convert_tf_checkpoint`)."""
    state = read_state_dict(path)
    try:
        net = PrimalNet(primal_config_from_state(state))
    except KeyError as exc:
        raise PolicyError(f"{path}: not a PRIMAL checkpoint (no key {exc})") from exc
    load_strict(net, state, str(path))
    return PrimalPolicy(net, f"primal:{Path(path).name}", threads)


_CONVS = ("conv1", "conv1a", "conv1b", "conv2", "conv2a", "conv2b", "conv3")
_DENSE = {"fully_connected": "goal_layer", "fully_connected_1": "h1", "fully_connected_2": "h2"}
_HEADS = {"fully_connected_3": "policy_layer", "fully_connected_4": "value",
          "fully_connected_5": "blocking", "fully_connected_6": "on_goal"}
LSTM_KERNEL, LSTM_BIAS = "rnn/basic_lstm_cell/kernel", "rnn/basic_lstm_cell/bias"


def tf_variable_names() -> list[str]:
    """The variables of the published ``ACNet`` under :data:`TF_SCOPE` (without the scope)."""
    convs = [f"{'Conv' if k == 0 else f'Conv_{k}'}/{p}" for k in range(len(_CONVS)) for p in ("weights", "biases")]
    dense = [f"{name}/{p}" for name in _DENSE for p in ("weights", "biases")]
    return [*convs, *dense, LSTM_KERNEL, LSTM_BIAS, *(f"{name}/weights" for name in _HEADS)]


def _lstm_from_tf(kernel: np.ndarray, bias: np.ndarray, forget_bias: float = 1.0) -> dict[str, torch.Tensor]:
    """TF ``BasicLSTMCell`` kernel ``(in + H, 4H)`` (gates i, j, f, o) -> torch ``LSTMCell`` (gates i, f, g, o)."""
    hidden = kernel.shape[1] // 4
    order = [0, 2, 1, 3]  # torch's i, f, g, o taken from TF's i, j, f, o
    gates = np.split(kernel, 4, axis=1)
    b = np.split(bias, 4)
    weight = np.concatenate([gates[k] for k in order], axis=1).T  # (4H, in + H)
    bias_ih = np.concatenate([b[k] + (forget_bias if k == 2 else 0.0) for k in order])
    inp = kernel.shape[0] - hidden
    return {"lstm.weight_ih": torch.from_numpy(np.ascontiguousarray(weight[:, :inp])),
            "lstm.weight_hh": torch.from_numpy(np.ascontiguousarray(weight[:, inp:])),
            "lstm.bias_ih": torch.from_numpy(bias_ih.astype(np.float32)),
            "lstm.bias_hh": torch.zeros(4 * hidden)}


def torch_state_from_tf(variables: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """The torch state dict of TF variables named as :func:`tf_variable_names` lists (scope removed).

    Raises:
        PolicyError: a variable is missing or one under the scope is not PRIMAL's (optimizer slots
            such as ``.../Adam`` are ignored).
    """
    wanted = tf_variable_names()
    missing = [k for k in wanted if k not in variables]
    extra = sorted(k for k in variables if k not in wanted)
    if missing or extra:
        raise PolicyError(f"not PRIMAL's ACNet variables: missing {missing[:6]}, unexpected {extra[:6]}")
    out: dict[str, torch.Tensor] = {}
    for k, name in enumerate(_CONVS):
        tf_name = "Conv" if k == 0 else f"Conv_{k}"
        out[f"{name}.weight"] = torch.from_numpy(np.ascontiguousarray(variables[f"{tf_name}/weights"].transpose(3, 2, 0, 1)))
        out[f"{name}.bias"] = torch.from_numpy(np.asarray(variables[f"{tf_name}/biases"]))
    for tf_name, name in _DENSE.items():
        out[f"{name}.weight"] = torch.from_numpy(np.ascontiguousarray(variables[f"{tf_name}/weights"].T))
        out[f"{name}.bias"] = torch.from_numpy(np.asarray(variables[f"{tf_name}/biases"]))
    for tf_name, name in _HEADS.items():
        out[f"{name}.weight"] = torch.from_numpy(np.ascontiguousarray(variables[f"{tf_name}/weights"].T))
    out.update(_lstm_from_tf(variables[LSTM_KERNEL], variables[LSTM_BIAS]))
    return {k: v.float() for k, v in out.items()}


def read_tf_checkpoint(path: str | Path, scope: str = TF_SCOPE) -> dict[str, np.ndarray]:
    """The variables under ``scope`` of a TF checkpoint (prefix or directory), without the scope.

    Needs TensorFlow (``pip install 'llmdr[tf]'``); optimizer slots (``.../Adam``, ``.../Adam_1``) are skipped.
    """
    try:
        import tensorflow as tf
    except ImportError as exc:
        raise PolicyError(f"reading a TF checkpoint needs TensorFlow: pip install 'llmdr[tf]' ({exc})") from exc
    p = Path(path)
    prefix = tf.train.latest_checkpoint(str(p)) if p.is_dir() else str(p)
    if not prefix:
        raise PolicyError(f"no TF checkpoint in {p}")
    try:
        reader = tf.train.load_checkpoint(prefix)
    except Exception as exc:  # TF's own error types: say which file
        raise PolicyError(f"cannot read TF checkpoint {prefix}: {exc}") from exc
    names = reader.get_variable_to_shape_map()
    return {k[len(scope):]: reader.get_tensor(k) for k in names
            if k.startswith(scope) and not k.rsplit("/", 1)[-1].startswith("Adam")}


def convert_tf_checkpoint(source: str | Path, target: str | Path, scope: str = TF_SCOPE) -> Path:
    """Convert PRIMAL's TF1 checkpoint to a torch state dict that ``primal:TARGET`` loads strictly.

    Args:
        source: the checkpoint prefix (``.../model-123``) or its directory.
        target: the ``.pth`` file to write.
        scope: the variable scope of the network (the published code saves ``global/qvalues/``).

    Returns:
        ``target``.
    """
    state = torch_state_from_tf(read_tf_checkpoint(source, scope))
    net = PrimalNet(primal_config_from_state(state))
    load_strict(net, state, str(source))
    out = Path(target)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, out)
    return out
