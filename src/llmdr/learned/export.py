"""Export a trained :class:`~llmdr.learned.local_net.LocalNet` to ONNX with llmdr's metadata."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from llmdr.observations import ObservationSpec


def export_onnx(model: torch.nn.Module, spec: ObservationSpec, path: str | Path, extra: dict[str, str] | None = None) -> Path:
    """Write ``model`` as ONNX: input ``obs`` ``(N, C, S, S)``, output ``logits`` ``(N, 5)``.

    Args:
        model: maps ``(N, C, S, S)`` float32 to ``(N, 5)`` logits in ``Action`` order.
        spec: the observation it was trained on (stored as ``metadata_props``).
        path: the ``.onnx`` file to write.
        extra: more metadata (e.g. the training command).

    Returns:
        The path written.
    """
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    dummy = torch.zeros((2, *spec.shape), dtype=torch.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model, (dummy,), str(path), input_names=["obs"], output_names=["logits"],
            dynamic_axes={"obs": {0: "agents"}, "logits": {0: "agents"}}, opset_version=17, dynamo=False,
        )
    proto = onnx.load(str(path))
    flush_tiny_weights(proto)
    meta = {**spec.to_metadata(), "llmdr.output": "logits", "llmdr.actions": "stay,up,down,left,right", **(extra or {})}
    del proto.metadata_props[:]
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    return path


def flush_tiny_weights(proto: object, threshold: float = 1e-12) -> int:
    """Set initializer entries with ``|w| < threshold`` to zero, in place; returns how many changed.

    Weight decay drives dead units' weights towards zero, into float32 denormals, which make
    CPU inference many times slower; zero is exact for them."""
    from onnx import numpy_helper

    changed = 0
    graph = proto.graph  # type: ignore[attr-defined]
    for i, init in enumerate(graph.initializer):
        arr = numpy_helper.to_array(init)
        if arr.dtype.kind != "f":
            continue
        tiny = (np.abs(arr) < threshold) & (arr != 0)
        if tiny.any():
            changed += int(tiny.sum())
            graph.initializer[i].CopyFrom(numpy_helper.from_array(np.where(tiny, 0, arr).astype(arr.dtype), init.name))
    return changed
