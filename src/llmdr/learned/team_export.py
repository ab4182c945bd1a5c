"""Team networks as explicit step functions: for training, and for ONNX export with the state as inputs/outputs.

:class:`StepModule` wraps a DHC, DCC, PRIMAL, SACHA or EPH network as
``forward(*inputs, *state) -> (scores, *next_state)`` with the inputs and state of its
:class:`~llmdr.learned.team_obs.TeamArch`; :func:`export_team_onnx` traces it to ONNX (dynamic
number of agents) with the metadata :func:`~llmdr.learned.team_onnx.load_team_onnx` reads, and
:func:`convert_precision` stores the weights as float16 (computed in float32) or quantises them to
int8 (onnxruntime's dynamic quantisation). Needs torch and onnx (the ``train`` extra).
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from llmdr.instance import Instance
from llmdr.learned.dcc import DccConfig, DccNet
from llmdr.learned.dhc import DhcConfig, DhcNet
from llmdr.learned.eph import EphNet
from llmdr.learned.primal import PrimalConfig, PrimalNet
from llmdr.learned.sacha import SachaConfig, SachaNet
from llmdr.learned.team_obs import TEAM_ARCHS, TeamArch, TeamInputs
from llmdr.learned.team_onnx import State, StepPolicy

TeamNet = DhcNet | DccNet | PrimalNet | SachaNet
PRECISIONS = ("float32", "float16", "int8")


def arch_of(net: nn.Module) -> TeamArch:
    """The :class:`TeamArch` of a team network (EPH before DCC: it is a subclass)."""
    for cls, name in ((EphNet, "eph"), (DccNet, "dcc"), (DhcNet, "dhc"), (PrimalNet, "primal"), (SachaNet, "sacha")):
        if isinstance(net, cls):
            return TEAM_ARCHS[name]
    raise TypeError(f"not a team network: {type(net).__name__}")


def build_team_net(arch: str, width: int | None = None, hidden: int | None = None, radius: int = 4) -> TeamNet:
    """A freshly initialised network of ``arch``; ``width`` / ``hidden`` default to the published sizes.

    Args:
        arch: one of :data:`~llmdr.learned.team_obs.TEAM_ARCHS`.
        width: convolution channels (DHC ``cnn_channel``, SACHA ``hidden_channels``; unused otherwise).
        hidden: recurrent size (``hidden_dim``; PRIMAL's ``rnn_size``).
        radius: observation radius (PRIMAL's view is its published 10x10).

    SACHA is built with ``memory=False`` (its state at zeros every step, as its published evaluation runs) and
    the ``view`` heuristic (with the published ``map`` scaling the imitation learner did not learn: loss 1.26,
    accuracy 0.58 after 1,000 s, where the same run on ``view`` learns; see the SACHA model card).
    """
    if arch == "dhc":
        return DhcNet(DhcConfig(radius=radius, cnn_channel=width or 128, hidden_dim=hidden or 256))
    if arch in ("dcc", "eph"):
        config = DccConfig(radius=radius, hidden_dim=hidden or 256)
        return EphNet(config) if arch == "eph" else DccNet(config)
    if arch == "primal":
        return PrimalNet(PrimalConfig(rnn_size=hidden or 512))
    if arch == "sacha":
        # memory off, as SACHA's published evaluation runs it (see team_learning: the carried state diverges)
        return SachaNet(SachaConfig(radius=radius, hidden_channels=width or 128, hidden_dim=hidden or 256, memory=False,
                                    heuristic="view"))
    raise ValueError(f"unknown team architecture {arch!r}; known: {', '.join(TEAM_ARCHS)}")


def state_sizes(net: TeamNet) -> tuple[int, ...]:
    """The size of each state array of ``net`` (``(N, size)`` each)."""
    if isinstance(net, PrimalNet):
        return (net.config.rnn_size, net.config.rnn_size)
    return (net.config.hidden_dim,)


def window_radius(net: TeamNet) -> int:
    """The ``radius`` :class:`TeamInputs` takes: the window radius, or PRIMAL's view side."""
    return net.config.view if isinstance(net, PrimalNet) else net.config.radius


class StepModule(nn.Module):
    """``forward(*inputs, *state) -> (scores, *next_state)``: one team step of ``net`` with explicit state.

    Args:
        net: the team network (its parameters stay its own: the state dict keeps the published layout).
    """

    def __init__(self, net: TeamNet) -> None:
        super().__init__()
        self.net = net
        self.arch = arch_of(net)

    def forward(self, *args: torch.Tensor) -> tuple[torch.Tensor, ...]:
        net = self.net
        if isinstance(net, PrimalNet):
            view, goal, h, c = args
            logits, (h, c) = net.team_step(view, goal, (h, c))
            return logits, h, c
        if isinstance(net, DccNet):  # DCC and EPH
            obs, last, positions, hidden = args
            q, hidden = net.team_step(obs, last, positions, hidden)
            return q, hidden
        obs, positions, hidden = args
        q, hidden = net.team_step(obs, positions, hidden)  # DHC and SACHA
        return q, hidden


class TorchRunner:
    """A :data:`~llmdr.learned.team_onnx.Runner` running a :class:`StepModule` under ``torch.no_grad``."""

    def __init__(self, step: StepModule) -> None:
        self.step = step

    def __call__(self, feed: dict[str, np.ndarray], state: State) -> tuple[np.ndarray, State]:
        with torch.no_grad():
            out = self.step(*(torch.from_numpy(feed[n]) for n in self.step.arch.inputs), *(torch.from_numpy(s) for s in state))
        return out[0].numpy(), tuple(o.numpy() for o in out[1:])


def step_policy(net: TeamNet, name: str) -> StepPolicy:
    """``net`` as a :class:`StepPolicy` run by torch (the learner's rollouts and validation); SACHA's state is
    carried only when its config says ``memory``."""
    if isinstance(net, SachaNet):
        inputs = TeamInputs(arch_of(net), window_radius(net), net.config.k_obs, net.config.heuristic)
        memory = net.config.memory
    else:
        inputs, memory = TeamInputs(arch_of(net), window_radius(net)), True
    return StepPolicy(name, arch_of(net), inputs, TorchRunner(StepModule(net)), state_sizes(net), memory=memory)


def _dummy_inputs(net: TeamNet) -> tuple[torch.Tensor, ...]:
    """Inputs of four agents, three of them in each other's view (every branch of the step is traced)."""
    n = 4
    positions = torch.tensor([[0, 0], [0, 1], [2, 2], [8, 8]], dtype=torch.long)
    gen = torch.Generator().manual_seed(0)
    state = tuple(torch.rand((n, s), generator=gen) for s in state_sizes(net))
    if isinstance(net, PrimalNet):
        v = net.config.view
        return (torch.rand((n, 4, v, v), generator=gen), torch.rand((n, 3), generator=gen), *state)
    side = 2 * net.config.radius + 1
    if isinstance(net, SachaNet):
        return (torch.rand((n, net.config.k_obs, 3, side, side), generator=gen), positions, *state)
    obs = torch.rand((n, net.config.in_channels, side, side), generator=gen)
    if isinstance(net, DccNet):
        return (obs, torch.eye(5)[[0, 1, 2, 4]], positions, *state)
    return (obs, positions, *state)


def team_metadata(net: TeamNet) -> dict[str, str]:
    """What :func:`~llmdr.learned.team_onnx.load_team_onnx` reads: architecture, action order, sizes, options."""
    arch = arch_of(net)
    meta = {"llmdr.arch": arch.name, "llmdr.actions": ",".join(arch.actions), "llmdr.output": "scores",
            "llmdr.radius": str(window_radius(net)),
            **{f"llmdr.state.{s}": str(size) for s, size in zip(arch.states, state_sizes(net))}}
    if isinstance(net, SachaNet):
        meta |= {"llmdr.k_obs": str(net.config.k_obs), "llmdr.sacha.communication": str(int(net.config.communication)),
                 "llmdr.memory": str(int(net.config.memory)), "llmdr.sacha.heuristic": net.config.heuristic}
    if isinstance(net, DccNet):
        meta["llmdr.selective"] = str(int(net.config.selective))
    return meta


def export_team_onnx(net: TeamNet, path: str | Path, extra: dict[str, str] | None = None) -> Path:
    """Write ``net``'s step as ONNX: inputs ``arch.inputs + arch.states``, outputs ``scores`` and ``next_<state>``.

    Args:
        net: the team network.
        path: the ``.onnx`` file to write.
        extra: more metadata (e.g. the training command).

    Returns:
        The path written.
    """
    import onnx

    from llmdr.learned.export import flush_tiny_weights

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    step = StepModule(net.eval()).eval()
    arch = step.arch
    inputs, outputs = [*arch.inputs, *arch.states], ["scores", *(f"next_{s}" for s in arch.states)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(step, _dummy_inputs(net), str(path), input_names=inputs, output_names=outputs,
                          dynamic_axes={name: {0: "agents"} for name in inputs + outputs}, opset_version=17, dynamo=False)
    proto = onnx.load(str(path))
    flush_tiny_weights(proto)
    _set_metadata(proto, {**team_metadata(net), **(extra or {})})
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    return path


def _set_metadata(proto: object, meta: dict[str, str]) -> None:
    props = proto.metadata_props  # type: ignore[attr-defined]
    del props[:]
    for key, value in meta.items():
        entry = props.add()
        entry.key, entry.value = key, value


def convert_precision(source: str | Path, target: str | Path, precision: str) -> Path:
    """A copy of an ONNX model with its weights stored in ``precision``.

    Args:
        source: a float32 model.
        target: where to write.
        precision: ``float32`` (a copy), ``float16`` (every float initializer stored as float16 and cast
            back to float32 when loaded: half the size, float32 arithmetic) or ``int8`` (onnxruntime's
            dynamic quantisation of the matrix products' weights).

    Returns:
        ``target``.
    """
    import onnx

    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    proto = onnx.load(str(source))
    if precision == "int8":
        from onnxruntime.quantization import QuantType, quantize_dynamic

        quiet = logging.getLogger().level
        logging.getLogger().setLevel(logging.ERROR)  # the quantiser warns about every non-float tensor
        try:
            quantize_dynamic(str(source), str(target), weight_type=QuantType.QInt8)
        finally:
            logging.getLogger().setLevel(quiet)
        out = onnx.load(str(target))
        _set_metadata(out, {p.key: p.value for p in proto.metadata_props} | {"llmdr.precision": "int8"})
        onnx.save(out, str(target))
        return target
    if precision == "float16":
        _store_half(proto)
    _set_metadata(proto, {p.key: p.value for p in proto.metadata_props} | {"llmdr.precision": precision})
    onnx.checker.check_model(proto)
    onnx.save(proto, str(target))
    return target


def _store_half(proto: object) -> None:
    """Replace each float32 initializer ``W`` by a float16 one and a ``Cast`` to float32 named ``W``, in place."""
    from onnx import TensorProto, helper, numpy_helper

    graph = proto.graph  # type: ignore[attr-defined]
    casts, keep = [], []
    for init in graph.initializer:
        arr = numpy_helper.to_array(init)
        if arr.dtype != np.float32 or arr.size < 16:  # small constants: not worth a cast
            keep.append(init)
            continue
        keep.append(numpy_helper.from_array(arr.astype(np.float16), init.name + "__fp16"))
        casts.append(helper.make_node("Cast", [init.name + "__fp16"], [init.name], to=TensorProto.FLOAT, name=init.name + "__cast"))
    del graph.initializer[:]
    graph.initializer.extend(keep)
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(casts + nodes)


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_trained` wrote and what its precision costs.

    Attributes:
        model: the exported model in the requested precision (the float32 one when that was asked).
        float32: the float32 model.
        precision: ``float32``, ``float16`` or ``int8``.
        size: bytes of ``model``.
        float32_size: bytes of ``float32``.
        agreement: share of (agent, step) argmax actions of ``model`` equal to the float32 model's on the
            instances given (1.0 for float32).
        episodes: how many episodes that was measured on.
    """

    model: Path
    float32: Path
    precision: str
    size: int
    float32_size: int
    agreement: float
    episodes: int

    def lines(self) -> list[str]:
        """Markdown bullet points for the model card."""
        mb = lambda b: f"{b / 1e6:.2f} MB"  # noqa: E731
        out = [f"- exported: `{self.float32.name}` (float32, {mb(self.float32_size)}, onnxruntime only: no torch at inference)"]
        if self.precision != "float32":
            out.append(f"- shipped precision: {self.precision} (`{self.model.name}`, {mb(self.size)}); argmax actions equal to the"
                       f" float32 model's on {self.agreement:.2%} of (agent, step) pairs over {self.episodes} seeded episodes")
        return out


def export_trained(arch: str, state_dict: Path, out: Path, precision: str, instances: list[Instance],
                   extra: dict[str, str] | None = None) -> ExportReport:
    """Export a trained team state dict to ONNX (``out/best.onnx``), and in ``precision`` (``out/best.<precision>.onnx``).

    Args:
        arch: the architecture.
        state_dict: the ``.pth`` written by the trainer (the published key layout).
        out: the folder to write to.
        precision: see :func:`convert_precision`.
        instances: episodes on which the precision's action agreement with float32 is measured.
        extra: more metadata.
    """
    from llmdr.learned.team_onnx import action_agreement, load_team_onnx
    from llmdr.learned.torch_policy import load_strict, read_state_dict

    state = read_state_dict(state_dict)
    hidden = hidden_from_state(arch, state)
    net = build_team_net(arch, _width_from_state(arch, state), hidden, _radius_from_state(arch, state))
    load_strict(net, state, str(state_dict))
    full = export_team_onnx(net, out / "best.onnx", extra)
    model, agreement = full, 1.0
    if precision != "float32":
        model = convert_precision(full, out / f"best.{precision}.onnx", precision)
        agreement = action_agreement(load_team_onnx(full), load_team_onnx(model), instances)
    return ExportReport(model, full, precision, model.stat().st_size, full.stat().st_size, agreement, len(instances))


def hidden_from_state(arch: str, state: dict[str, torch.Tensor]) -> int:
    """The recurrent size of a state dict of ``arch`` (``hidden`` of :func:`build_team_net`)."""
    key = {"primal": "lstm.weight_hh", "sacha": "memory_encoder.weight_hh"}.get(arch, "recurrent.weight_hh")
    return int(state[key].shape[1])


def _width_from_state(arch: str, state: dict[str, torch.Tensor]) -> int | None:
    return int(state["obs_encoder.0.weight"].shape[0]) if arch in ("dhc", "sacha") else None


def _radius_from_state(arch: str, state: dict[str, torch.Tensor]) -> int:
    if arch == "primal":
        return 4
    if arch in ("dcc", "eph"):
        return (round(state["comm.request_comm.position_embeddings.weight"].shape[1] ** 0.5) - 1) // 2
    if arch == "sacha":
        return (round((state["memory_encoder.weight_ih"].shape[1] / 16) ** 0.5) - 1) // 2
    return (round((state["recurrent.weight_ih"].shape[1] / 16) ** 0.5) + 1) // 2
