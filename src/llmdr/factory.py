"""Build policies and detectors from the short specs used by the CLI and configs.

Policy specs: ``greedy`` or ``greedy:noise=0.1,seed=3``; learned models: ``learned``,
``onnx:PATH``, ``dhc:CKPT``, ``dcc:CKPT``, ``python:MODULE:FACTORY`` (see :mod:`llmdr.learned.factories`). Detector specs: ``rules``, ``none``,
``llm:model=gpt-4o,prompt=digest,gate=rules`` (see :mod:`llmdr.llm.settings`).
Later modules register more kinds with :func:`register_policy` / :func:`register_detector`.

Seeds: ``make_policy(spec, seed=s)`` gives the policy the run's seed ``s`` (its optional
``reseed`` hook, see :mod:`llmdr.policies`); a ``seed=`` named in the spec wins over it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from llmdr.detection import DeadlockDetector, NoDetector, RuleDetector
from llmdr.errors import PolicyError
from llmdr.learned.factories import register_learned_policies
from llmdr.policies import GreedyPolicy, Policy, apply_seed

PolicyFactory = Callable[[str], Policy]
DetectorFactory = Callable[[str], DeadlockDetector]

_policies: dict[str, PolicyFactory] = {}
_SEED_OPTION_KINDS = ("greedy", "learned")  # kinds whose ARG is key=value options with a ``seed``
_detectors: dict[str, DetectorFactory] = {}


def parse_options(text: str) -> dict[str, Any]:
    """``a=1,b=x`` -> ``{"a": 1, "b": "x"}`` (ints and floats converted)."""
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        if "=" not in part:
            raise ValueError(f"expected key=value, got {part!r}")
        key, value = (s.strip() for s in part.split("=", 1))
        for cast in (int, float):
            try:
                out[key] = cast(value)
                break
            except ValueError:
                continue
        else:
            out[key] = value
    return out


def register_policy(kind: str, factory: PolicyFactory) -> None:
    """Make ``kind[:ARG]`` a policy spec; ``factory`` receives ``ARG`` (possibly empty)."""
    _policies[kind] = factory


def register_detector(kind: str, factory: DetectorFactory) -> None:
    """Make ``kind[:ARG]`` a detector spec; ``factory`` receives ``ARG``."""
    _detectors[kind] = factory


def _greedy(arg: str) -> Policy:
    return GreedyPolicy(**parse_options(arg))


register_policy("greedy", _greedy)
register_learned_policies(register_policy)
register_detector("rules", lambda arg: RuleDetector())
register_detector("none", lambda arg: NoDetector())


def _llm(arg: str) -> DeadlockDetector:
    from llmdr.llm.settings import detector_from_spec  # lazy: the LLM stack loads only when asked for

    return detector_from_spec(arg)


register_detector("llm", _llm)


def _split(spec: str) -> tuple[str, str]:
    kind, _, arg = spec.partition(":")
    return kind.strip(), arg


def make_policy(spec: str, seed: int | None = None) -> Policy:
    """A policy from its spec.

    Args:
        spec: ``kind[:ARG]``, e.g. ``learned`` or ``greedy:noise=0.1``.
        seed: the run's seed, given to the policy unless the spec names ``seed=`` itself;
            ``None`` leaves the policy's own default (0).

    Returns:
        The policy. Raises ``ValueError`` naming the known kinds for an unknown kind, and
        :class:`PolicyError` naming the spec when its factory fails.
    """
    kind, arg = _split(spec)
    if kind not in _policies:
        raise ValueError(f"unknown policy {spec!r}; known: {', '.join(sorted(_policies))}")
    try:
        policy = _policies[kind](arg)
    except PolicyError:
        raise
    except Exception as exc:  # a factory's own failure (bad option, broken user code): name the spec
        raise PolicyError(f"cannot build policy {spec!r}: {type(exc).__name__}: {exc}") from exc
    if seed is not None:
        apply_seed(policy, seed)
    return policy


def policy_record(spec: str, policy: Policy) -> dict[str, Any]:
    """What ran as the policy: its spec, name and effective seed (``None`` when it has none).

    ``resolved`` is the spec with the effective seed written out where the spec's options
    take one (``learned`` -> ``learned:seed=3``), so that the record reproduces the run.
    """
    seed = getattr(policy, "seed", None)
    seed = int(seed) if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) else None
    kind, arg = _split(spec)
    resolved = spec
    if seed is not None and kind in _SEED_OPTION_KINDS and "seed" not in parse_options(arg):
        resolved = f"{kind}:{arg + ',' if arg.strip() else ''}seed={seed}"
    return {"spec": spec, "resolved": resolved, "name": str(getattr(policy, "name", "")), "seed": seed}


def make_detector(spec: str) -> DeadlockDetector:
    """A detector from its spec; raises ``ValueError`` naming the known kinds."""
    kind, arg = _split(spec)
    if kind not in _detectors:
        raise ValueError(f"unknown detector {spec!r}; known: {', '.join(sorted(_detectors))}")
    return _detectors[kind](arg)
