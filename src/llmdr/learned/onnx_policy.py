"""ONNX models as policies (onnxruntime, one batched call per step), and the shipped model.

The documented model interface:

- one input, float32 ``(N, C, 2r+1, 2r+1)``: the windows of all ``N`` agents (``N`` may
  be a dynamic dimension), channels as in :mod:`llmdr.observations`;
- one (first) output, float32 ``(N, 5)``: logits (default) or probabilities, each row a function of
  its agent's window alone, whatever the other rows of the batch (llmdr reuses the row of a window it has
  evaluated before in the episode);
- optional ``metadata_props``: ``llmdr.radius``, ``llmdr.channels`` (comma-separated),
  ``llmdr.outside_is_obstacle`` (``1``/``0``), ``llmdr.output`` (``logits``/``probs``),
  ``llmdr.actions`` (output order, default ``stay,up,down,left,right``), ``llmdr.temperature``
  (sampling temperature to run it with, default 0: the argmax). Without them the
  input is read as the DHC layout (6 channels, radius from the input shape).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.errors import PolicyError
from llmdr.learned.local_policy import ACTION_NAMES, LocalPolicy
from llmdr.observations import DHC_CHANNELS, Float32Array, ObservationSpec
from llmdr.types import NUM_ACTIONS

SHIPPED_MODEL = "llmdr_local.onnx"
SHIPPED_WEIGHTS = {"default": SHIPPED_MODEL, "ordered": "llmdr_local_ordered.onnx"}
"""The shipped local models by their ``weights=`` name: ``default`` imitates PIBT with random ties (the
default since 2026-12-24); ``ordered`` is the model shipped before it, which imitates PIBT with its ties in
``Action`` order (better on crowded warehouse aisles under POGEMA's rules, worse on maps of rooms and
doors; each has its model card beside it)."""


def shipped_model_path(weights: str = "default") -> Path:
    """Path of a model that ships inside the package (``llmdr/data/llmdr_local.onnx`` by default).

    Raises:
        PolicyError: ``weights`` is not a name of :data:`SHIPPED_WEIGHTS`.
    """
    if weights not in SHIPPED_WEIGHTS:
        raise PolicyError(f"learned: weights must be one of {', '.join(SHIPPED_WEIGHTS)}, got {weights!r}")
    return Path(str(resources.files("llmdr") / "data" / SHIPPED_WEIGHTS[weights]))


def _session(path: Path, threads: int) -> Any:
    try:
        import onnxruntime as ort
    except ImportError as exc:  # a broken install: it is a core dependency
        raise PolicyError("ONNX policies need onnxruntime: pip install onnxruntime") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:
        raise PolicyError(f"cannot load ONNX model {path}: {exc}") from exc


def _static_dim(dim: Any) -> int | None:
    return dim if isinstance(dim, int) and dim > 0 else None


def model_spec(path: Path, inputs: list[Any], outputs: list[Any], meta: dict[str, str]) -> ObservationSpec:
    """The observation spec of an ONNX model, checked against its declared input and output shapes."""
    if len(inputs) != 1:
        raise PolicyError(f"{path}: expected one input (N, C, S, S), the model has {len(inputs)}: {[i.name for i in inputs]}")
    shape = list(inputs[0].shape)
    if len(shape) != 4:
        raise PolicyError(f"{path}: input {inputs[0].name!r} has shape {shape}; expected 4 dimensions (N, C, S, S)")
    side = _static_dim(shape[2]) or _static_dim(shape[3])
    default = ObservationSpec((side - 1) // 2 if side and side % 2 == 1 else 4, DHC_CHANNELS)
    try:
        spec = ObservationSpec.from_metadata(meta, default)
    except ValueError as exc:
        raise PolicyError(f"{path}: bad llmdr metadata: {exc}") from exc
    want = [len(spec.channels), spec.size, spec.size]
    for got, exp, what in zip(shape[1:], want, ("channels", "height", "width")):
        if _static_dim(got) is not None and got != exp:
            raise PolicyError(
                f"{path}: input {inputs[0].name!r} has shape {shape} but the observation has "
                f"{what} {exp} (channels {','.join(spec.channels)}, radius {spec.radius})"
            )
    out = list(outputs[0].shape) if outputs else []
    if len(out) != 2 or (_static_dim(out[1]) is not None and out[1] != NUM_ACTIONS):
        raise PolicyError(f"{path}: output {outputs[0].name if outputs else '?'!r} has shape {out}; expected (N, 5)")
    return spec


class OnnxPolicy(LocalPolicy):
    """A policy backed by an ONNX model (see the module docstring for the interface).

    Args:
        path: the ``.onnx`` file.
        name: the policy's name (default: the file stem).
        threads: onnxruntime intra-op threads (1 is fastest for one small model per process).
        seed: seed of the priority tie-breaks and of sampling; ``None`` takes the run's seed.
        temperature: ``0``: the network's own distribution; ``> 0``: sample (see :class:`LocalPolicy`);
            ``None``: the model's ``llmdr.temperature`` metadata, else 0.
    """

    def __init__(self, path: str | Path, name: str | None = None, threads: int = 1, seed: int | None = None,
                 temperature: float | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise PolicyError(f"ONNX model not found: {self.path}")
        self.session = _session(self.path, threads)
        meta = dict(self.session.get_modelmeta().custom_metadata_map)
        spec = model_spec(self.path, self.session.get_inputs(), self.session.get_outputs(), meta)
        self._input = self.session.get_inputs()[0].name
        self._output = self.session.get_outputs()[0].name
        self.metadata = meta
        order = meta.get("llmdr.actions", ",".join(ACTION_NAMES)).split(",")
        if temperature is None:
            try:
                temperature = float(meta.get("llmdr.temperature", 0.0))
            except ValueError as exc:
                raise PolicyError(f"{self.path}: bad llmdr.temperature metadata: {exc}") from exc
        super().__init__(self._run, spec, name or self.path.stem, meta.get("llmdr.output", "logits"), order, seed, temperature)

    def _run(self, obs: Float32Array) -> np.ndarray:
        return np.asarray(self.session.run([self._output], {self._input: obs})[0])


def shipped_policy(weights: str = "default", **options: Any) -> OnnxPolicy:
    """The learned policy that ships with llmdr (``--policy learned``; ``learned:weights=ordered``: the previous
    model, see :data:`SHIPPED_WEIGHTS`)."""
    path = shipped_model_path(str(weights))
    if not path.is_file():
        raise PolicyError(f"the shipped model is missing from the installation: {path}")
    return OnnxPolicy(path, name="learned", **options)
