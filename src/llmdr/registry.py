"""Spec strings -> objects: policies, detectors and methods.

The only module that imports the plugin factories (:mod:`llmdr.learned.factories`, and
:mod:`llmdr.llm.settings` when an ``llm`` detector is asked for). The core loop
(:mod:`llmdr.runner`) receives the objects built here and never reads a spec itself.

Policy specs: ``greedy`` or ``greedy:noise=0.1,seed=3``; learned models: ``learned``,
``onnx:PATH``, ``dhc:CKPT``, ``dcc:CKPT``, ``primal:CKPT``, ``sacha:CKPT``, ``eph:CKPT``,
``python:MODULE:FACTORY`` (see
:mod:`llmdr.learned.factories`; ``eph:CKPT,ensemble=1`` builds EPH's ensemble, which
:func:`llmdr.run_episode` runs as one episode per member, see :mod:`llmdr.learned.eph_ensemble`); POGEMA policies: ``pogema:astar``, ``pogema:MODULE:FACTORY`` (see
:mod:`llmdr.integrations.pogema`; needs the ``pogema`` extra). Detector specs: ``rules``, ``none``,
``llm:model=gpt-4o,prompt=digest,gate=rules`` (see :mod:`llmdr.llm.settings`). More kinds
are added with :func:`register_policy` / :func:`register_detector`; methods (``base``,
``shield``, ``pibt``, ``llmdr``, ``lacam``) with :func:`register_method`. A method spec may carry
options (``lacam:time=2,refine=1``): the factory picked by its kind reads them from the config.

Seeds: ``make_policy(spec, seed=s)`` gives the policy the run's seed ``s`` (its optional
``reseed`` hook, see :mod:`llmdr.policies`); a ``seed=`` named in the spec wins over it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.detection import DeadlockDetector, NoDetector, RuleDetector
from llmdr.errors import PolicyError
from llmdr.learned.factories import register_learned_policies
from llmdr.methods import BaseMethod, LacamMethod, Method, PibtMethod, ShieldMethod
from llmdr.policies import GreedyPolicy, Policy, apply_seed
from llmdr.results import METHODS, RunConfig
from llmdr.runner import LlmdrMethod
from llmdr.specs import parse_options, split_spec
from llmdr.strategies import Resolver

PolicyFactory = Callable[[str], Policy]
DetectorFactory = Callable[[str], DeadlockDetector]
MethodFactory = Callable[[RunConfig, "DeadlockDetector | None", "Resolver | None"], Method]

_SPEC_OPTION_KINDS = ("greedy", "learned")  # kinds whose ARG is key=value options (seed, temperature)


def _greedy(arg: str) -> Policy:
    return GreedyPolicy(**parse_options(arg))


def _llm(arg: str) -> DeadlockDetector:
    from llmdr.llm.settings import detector_from_spec  # lazy: the LLM stack loads only when asked for

    return detector_from_spec(arg)


def _pogema(arg: str) -> Policy:
    from llmdr.integrations.pogema import policy_from_spec  # lazy: pogema loads only when asked for

    return policy_from_spec(arg)


def _default_policies() -> dict[str, PolicyFactory]:
    table: dict[str, PolicyFactory] = {"greedy": _greedy, "pogema": _pogema}
    register_learned_policies(table.__setitem__)
    return table


_policies: dict[str, PolicyFactory] = _default_policies()
_detectors: dict[str, DetectorFactory] = {
    "rules": lambda arg: RuleDetector(),
    "none": lambda arg: NoDetector(),
    "llm": _llm,
}


@dataclass(frozen=True)
class _MethodEntry:
    """A registered method: its class (which says what it needs) and how to build it for one episode."""

    cls: type
    build: MethodFactory


_methods: dict[str, _MethodEntry] = {
    "base": _MethodEntry(BaseMethod, lambda config, detector, resolver: BaseMethod()),
    "shield": _MethodEntry(ShieldMethod, lambda config, detector, resolver: ShieldMethod(config.seed)),
    "pibt": _MethodEntry(PibtMethod, lambda config, detector, resolver: PibtMethod(config.seed)),
    "llmdr": _MethodEntry(LlmdrMethod, lambda config, detector, resolver: LlmdrMethod.from_config(
        config, _detector_for(config, detector), resolver)),
    "lacam": _MethodEntry(LacamMethod, lambda config, detector, resolver: _lacam(config)),
}
assert set(_methods) == set(METHODS), "every RunConfig method has a factory"


def _lacam(config: RunConfig) -> LacamMethod:
    options = config.method_options
    return LacamMethod(options.get("time", 5.0), options.get("refine", 0.0), config.seed, name=config.method)


@dataclass(frozen=True)
class MethodNeeds:
    """What a method needs built before an episode: a base policy, a deadlock detector."""

    policy: bool
    detector: bool


def method_needs(name: str) -> MethodNeeds:
    """Whether method ``name`` (a kind or a spec such as ``lacam:time=2``) uses a policy and a detector
    (read from its class, nothing is built)."""
    cls = _method_entry(name).cls
    return MethodNeeds(bool(getattr(cls, "uses_policy", True)), bool(getattr(cls, "uses_detector", False)))


def _method_entry(name: str) -> _MethodEntry:
    """The entry of method ``name`` (a kind or a spec); ``ValueError`` naming the known kinds otherwise."""
    kind = split_spec(name)[0]
    if kind not in _methods:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(sorted(_methods))}")
    return _methods[kind]


def register_policy(kind: str, factory: PolicyFactory) -> None:
    """Make ``kind[:ARG]`` a policy spec; ``factory`` receives ``ARG`` (possibly empty)."""
    _policies[kind] = factory


def register_detector(kind: str, factory: DetectorFactory) -> None:
    """Make ``kind[:ARG]`` a detector spec; ``factory`` receives ``ARG``."""
    _detectors[kind] = factory


def register_method(name: str, factory: MethodFactory, cls: type) -> None:
    """Make ``name`` a method: ``factory(config, detector, resolver)`` builds it for one episode;
    ``cls`` (with ``uses_policy`` and ``uses_detector``) says what it needs."""
    _methods[name] = _MethodEntry(cls, factory)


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
    kind, arg = split_spec(spec)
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


def make_detector(spec: str) -> DeadlockDetector:
    """A detector from its spec; raises ``ValueError`` naming the known kinds."""
    kind, arg = split_spec(spec)
    if kind not in _detectors:
        raise ValueError(f"unknown detector {spec!r}; known: {', '.join(sorted(_detectors))}")
    return _detectors[kind](arg)


def make_method(config: RunConfig, detector: DeadlockDetector | None = None, resolver: Resolver | None = None) -> Method:
    """The method object of ``config.method``; the detector is built from ``config.detector`` when needed and not given."""
    return _method_entry(config.method).build(config, detector, resolver)


def _detector_for(config: RunConfig, detector: DeadlockDetector | None) -> DeadlockDetector:
    return detector if detector is not None else make_detector(config.detector)


def resolved_policy_spec(spec: str, policy: Policy) -> str:
    """``spec`` with the policy's effective seed and temperature written out where the spec takes options.

    ``learned`` -> ``learned:seed=3,temperature=1.0``: the record reproduces the run.
    """
    kind, arg = split_spec(spec)
    if kind not in _SPEC_OPTION_KINDS:
        return spec
    options = parse_options(arg)
    for key in ("seed", "temperature"):
        value = _number(getattr(policy, key, None))
        if value is not None and key not in options:
            options[key] = value
    return kind + (":" + ",".join(f"{k}={v}" for k, v in options.items()) if options else "")


def policy_record(spec: str, policy: Policy) -> dict[str, Any]:
    """What ran as the policy: its spec, resolved spec, name, effective seed (``None`` when it has none)
    and the digest of its weights file (:func:`policy_fingerprint`)."""
    seed = _number(getattr(policy, "seed", None))
    return {
        "spec": spec,
        "resolved": resolved_policy_spec(spec, policy),
        "name": str(getattr(policy, "name", "")),
        "seed": int(seed) if seed is not None else None,
        "weights": policy_fingerprint(spec),
    }


def policy_file(spec: str) -> Path | None:
    """The weights file a policy spec loads: the path it names (``onnx:PATH``, ``dhc:CKPT,...``), or the
    file of llmdr's own weights for ``learned`` and the plain architecture names; ``None`` otherwise."""
    from llmdr.learned.onnx_policy import shipped_model_path
    from llmdr.learned.team_onnx import TEAM_ARCHS, shipped_team_path

    kind, arg = split_spec(spec)
    named = Path(arg.split(",")[0]) if arg else None
    if named is not None and named.is_file():
        return named
    if kind == "learned":
        return shipped_model_path(str(parse_options(arg).get("weights", "default")))
    if kind in TEAM_ARCHS and shipped_team_path(kind).is_file():
        return shipped_team_path(kind)
    return None


def policy_fingerprint(spec: str) -> str | None:
    """A short digest of the weights file behind ``spec`` (:func:`policy_file`; ``None`` without one).

    Results rows record it and the bench's episode keys include it, so a results file resumed after
    a model changed runs its episodes again instead of mixing two models in one column.
    """
    path = policy_file(spec)
    if path is None:
        return None
    stat = path.stat()
    return _file_digest(str(path.resolve()), stat.st_mtime_ns, stat.st_size)


@lru_cache(maxsize=64)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:12]


def _number(value: Any) -> int | float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    return value.item() if isinstance(value, (np.integer, np.floating)) else value
