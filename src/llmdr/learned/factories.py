"""Policy specs of learned models: ``learned``, ``onnx:PATH``, ``dhc:CKPT``, ``dcc:CKPT``, ``primal:CKPT``,
``sacha:CKPT``, ``eph:CKPT``, ``python:MODULE:FACTORY``.

A team architecture's plain name (``dhc``, ``dcc``, ``primal``, ``sacha``, ``eph``, or with options
only: ``eph:full=1``) runs llmdr's own weights for it (``llmdr/data/<arch>.onnx``, onnxruntime, no
torch), named "<ARCH> architecture, weights trained by llmdr's imitation learning"; a checkpoint that
ends in ``.onnx`` (``dhc:runs/train-dhc/best.onnx``) is such an exported model; any other checkpoint
is a torch state dict in the authors' layout.

The architectures of other papers take options after the checkpoint: ``sacha:CKPT,comm=1``
(SACHA(C)), ``sacha:CKPT,memory=0`` (the hidden state kept at zeros, as the published
evaluation does), ``eph:CKPT`` (EPH*, the network alone) or ``eph:CKPT,full=1`` (EPH's tricks;
each also by name: ``tie_break=1,hybrid=1,escape=1,active_radius=4,hybrid_astar=finished``);
a checkpoint path given this way cannot contain a comma. ``eph:ensemble=1`` (``eph:CKPT,ensemble=1``)
is EPH's published ensemble, whole episodes under each of its trick settings, the best kept
(:mod:`llmdr.learned.eph_ensemble`; :func:`llmdr.run_episode` runs it).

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
    """``learned`` or ``learned:threads=1,seed=3,temperature=0``: the shipped model (``weights=ordered``: the
    model shipped before it, :data:`llmdr.learned.onnx_policy.SHIPPED_WEIGHTS`).

    Without ``seed=`` it samples with the run's seed (``make_policy(spec, seed=...)``);
    ``seed=`` in the spec fixes it for every run.
    """
    from llmdr.learned.onnx_policy import shipped_policy

    return shipped_policy(**_options(arg))


def onnx_policy(arg: str) -> Policy:
    """``onnx:PATH``: any ONNX model with llmdr's documented input and output; a team model exported
    by ``llmdr train --arch ARCH`` (its ``llmdr.arch`` metadata says so) runs as that architecture."""
    from llmdr.learned.onnx_policy import OnnxPolicy

    if not arg:
        raise PolicyError("onnx policy needs a path: --policy onnx:PATH")
    arch = _team_arch(arg)
    return team_onnx_policy(arch, arg) if arch else OnnxPolicy(arg)


def _team_arch(path: str) -> str:
    """The ``llmdr.arch`` metadata of the ONNX file at ``path`` (``""`` when absent or unreadable)."""
    try:
        import onnxruntime as ort

        meta = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    except Exception:  # noqa: BLE001 - OnnxPolicy reports what is wrong with the file
        return ""
    return str(meta.get("llmdr.arch", ""))


def _torch_policy(kind: str, arg: str) -> Policy:
    if not arg.strip() or _is_onnx(arg):
        return team_onnx_policy(kind, arg)
    try:
        from llmdr.learned.torch_policy import load_torch_policy
    except ImportError as exc:
        raise PolicyError(f"{kind} policies need torch: pip install 'llmdr[torch]' ({exc})") from exc
    return load_torch_policy(kind, arg)


def _is_onnx(arg: str) -> bool:
    """The spec names llmdr's own weights (nothing, or options only) or an exported ``.onnx`` model."""
    first = arg.partition(",")[0].strip()
    return not first or "=" in first or first.endswith(".onnx")


def team_onnx_policy(kind: str, arg: str) -> Policy:
    """``dhc``, ``eph:full=1``, ``sacha:memory=0``: llmdr's own weights; ``dhc:PATH.onnx[,options]``: an exported model."""
    from llmdr.learned.team_onnx import load_team_onnx, shipped_team_policy

    first, _, rest = arg.partition(",")
    path = first.strip() if first.strip().endswith(".onnx") else ""
    options = _options(rest if path else arg)
    memory = _flag(options, "memory", True, kind) if kind == "sacha" and "memory" in options else None
    tricks = None
    if kind == "eph":
        from llmdr.learned.eph_tricks import eph_tricks_from_options

        if "selective" in options:
            raise PolicyError("eph: selective is fixed in an exported model (its llmdr.selective metadata); "
                              "a torch checkpoint takes it: --policy eph:CKPT.pth,selective=0")
        tricks = eph_tricks_from_options(options)
        options = {}
    if options:
        known = "; known: memory (communication is fixed in an exported model)" if kind == "sacha" else ""
        raise PolicyError(f"unknown {kind} options {sorted(options)}{known}")
    if not path:
        return shipped_team_policy(kind, tricks, memory)
    return load_team_onnx(path, tricks=tricks, memory=memory, expect=kind)


def _checkpoint_and_options(kind: str, arg: str) -> tuple[str, dict[str, Any]]:
    """``CKPT`` or ``CKPT,key=value,...`` -> the path and the options."""
    path, _, rest = arg.partition(",")
    if not path.strip():
        raise PolicyError(f"{kind} policy needs a checkpoint: --policy {kind}:CHECKPOINT")
    return path.strip(), _options(rest)


def _flag(options: dict[str, Any], key: str, default: bool, kind: str) -> bool:
    value = options.pop(key, int(default))
    if value not in (0, 1):
        raise PolicyError(f"{kind}: {key} must be 0 or 1, got {value!r}")
    return bool(value)


def arch_policy(kind: str, arg: str) -> Policy:
    """``primal:CKPT``, ``sacha:CKPT[,comm=1][,memory=0][,heuristic=view]``, ``eph:CKPT[,full=1|tie_break=1,...]`` (torch)."""
    if _is_onnx(arg):
        return team_onnx_policy(kind, arg)
    path, options = _checkpoint_and_options(kind, arg)
    try:
        from llmdr.learned import eph, primal, sacha
    except ImportError as exc:
        raise PolicyError(f"{kind} policies need torch: pip install 'llmdr[torch]' ({exc})") from exc
    if kind == "sacha":
        comm, memory = _flag(options, "comm", False, kind), _flag(options, "memory", True, kind)
        heuristic = options.pop("heuristic", "map")
        if options:
            raise PolicyError(f"unknown sacha options {sorted(options)}; known: comm, memory, heuristic")
        from llmdr.learned.team_obs import SACHA_HEURISTICS

        if heuristic not in SACHA_HEURISTICS:
            raise PolicyError(f"sacha: heuristic must be one of {SACHA_HEURISTICS} (map: published, view: llmdr's "
                              f"training), got {heuristic!r}")
        return sacha.load_sacha(path, communication=comm, memory=memory, heuristic=heuristic)
    if kind == "eph":
        selective = _flag(options, "selective", True, kind)
        return eph.load_eph(path, eph.eph_tricks_from_options(options), selective=selective)
    if options:
        raise PolicyError(f"{kind} takes no options, got {sorted(options)}")
    return primal.load_primal(path)


def eph_policy(arg: str) -> Policy:
    """``eph[:CKPT][,options]``; with ``ensemble=1`` (or ``ensemble=movingai|random``) EPH's ensemble
    (:class:`~llmdr.learned.eph_ensemble.EphEnsemble`) over the policy the rest of the spec names."""
    from llmdr.learned.eph_ensemble import EphEnsemble, split_ensemble

    base_arg, members = split_ensemble(arg)
    if members is None:
        return arch_policy("eph", base_arg)
    base_spec = f"eph:{base_arg}" if base_arg else "eph"
    return EphEnsemble(arch_policy("eph", base_arg), base_spec, members)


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
    register("primal", lambda arg: arch_policy("primal", arg))
    register("sacha", lambda arg: arch_policy("sacha", arg))
    register("eph", eph_policy)
    register("python", python_policy)
