"""Export a trained :class:`~llmdr.learned.local_net.LocalNet` to ONNX with llmdr's metadata."""

from __future__ import annotations

import warnings
from pathlib import Path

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
    meta = {**spec.to_metadata(), "llmdr.output": "logits", "llmdr.actions": "stay,up,down,left,right", **(extra or {})}
    del proto.metadata_props[:]
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    return path


def set_metadata(path: str | Path, metadata: dict[str, str]) -> Path:
    """Add or replace ``metadata_props`` entries of an ONNX file in place."""
    import onnx

    proto = onnx.load(str(path))
    current = {p.key: p.value for p in proto.metadata_props}
    current.update(metadata)
    del proto.metadata_props[:]
    for key, value in current.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(proto, str(path))
    return Path(path)
