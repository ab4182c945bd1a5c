"""Policy specs of learned models: ``learned``, ``onnx:PATH``, ``dhc:CKPT``, ``dcc:CKPT``, ``python:MODULE:FACTORY``.

Every factory imports its backend (onnxruntime, torch) only when called, so registering
them costs nothing and the core never imports torch.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from llmdr.errors import PolicyError
from llmdr.policies import Policy
from llmdr.specs import parse_options


def _options(arg: str) -> dict[str, Any]:
    try:
        return parse_options(arg)
    except ValueError as exc:
        raise PolicyError(str(exc)) from exc


def learned_policy(arg: str) -> Policy:
    """``learned`` or ``learned:threads=1,seed=3,temperature=0``: the shipped model.

    Without ``seed=`` it samples with the run's seed (``make_policy(spec, seed=...)``);
    ``seed=`` in the spec fixes it for every run.
    """
    from llmdr.learned.onnx_policy import shipped_policy

    return shipped_policy(**_options(arg))


def onnx_policy(arg: str) -> Policy:
    """``onnx:PATH``: any ONNX model with llmdr's documented input and output."""
    from llmdr.learned.onnx_policy import OnnxPolicy

    if not arg:
        raise PolicyError("onnx policy needs a path: --policy onnx:PATH")
    return OnnxPolicy(arg)


def _torch_policy(kind: str, arg: str) -> Policy:
    if not arg:
        raise PolicyError(f"{kind} policy needs a checkpoint: --policy {kind}:CHECKPOINT")
    try:
        from llmdr.learned.torch_policy import load_torch_policy
    except ImportError as exc:
        raise PolicyError(f"{kind} policies need torch: pip install 'llmdr[torch]' ({exc})") from exc
    return load_torch_policy(kind, arg)


def python_policy(arg: str) -> Policy:
    """``python:MODULE:FACTORY``: ``FACTORY()`` from an importable module, any object implementing ``Policy``.

    The object may implement the optional ``reseed(seed)`` to receive the run's seed.
    """
    module_name, _, attr = arg.rpartition(":")
    if not module_name or not attr:
        raise PolicyError(f"python policy spec must be python:MODULE:FACTORY, got python:{arg}")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise PolicyError(f"cannot load python:{arg}: {exc}") from exc
    try:
        policy = factory()
    except Exception as exc:  # the user's factory failed: name it
        raise PolicyError(f"python:{arg}: the factory raised {type(exc).__name__}: {exc}") from exc
    if not isinstance(policy, Policy):
        raise PolicyError(f"python:{arg} returned {type(policy).__name__}, which does not implement Policy "
                          "(name, reset, action_probs, get_state, set_state)")
    return policy


def register_learned_policies(register: Callable[[str, Callable[[str], Policy]], None]) -> None:
    """Register the learned policy kinds with ``register(kind, factory)``."""
    register("learned", learned_policy)
    register("onnx", onnx_policy)
    register("dhc", lambda arg: _torch_policy("dhc", arg))
    register("dcc", lambda arg: _torch_policy("dcc", arg))
    register("python", python_policy)
