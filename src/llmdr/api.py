"""Running an episode from a configuration: build what the config names, then run the core loop.

:func:`run_episode` is the library's main entry point. Objects passed in are used as they
are; whatever is missing is built from the config's spec strings by :mod:`llmdr.registry`.
The result's config records what actually ran (the policy's resolved spec with its seed
and temperature, the detector's spec, the resolver's settings).

A policy spec that names EPH's ensemble (``eph:ensemble=1``, see :mod:`llmdr.learned.eph_ensemble`)
runs one episode per member here and returns the best, so ``llmdr run``, ``llmdr bench`` and
Python all run it the same way.
"""

from __future__ import annotations

from dataclasses import replace

from llmdr.detection import DeadlockDetector
from llmdr.instance import Instance
from llmdr.learned.eph_ensemble import EphEnsemble, run_ensemble
from llmdr.policies import Policy, apply_seed
from llmdr.registry import make_method, make_policy, policy_record, resolved_policy_spec
from llmdr.results import RunConfig
from llmdr.runner import Episode, run_with
from llmdr.strategies import Resolver


def run_episode(
    instance: Instance,
    config: RunConfig | None = None,
    policy: Policy | None = None,
    detector: DeadlockDetector | None = None,
    resolver: Resolver | None = None,
    semantics: str | None = None,
) -> Episode:
    """Run one episode with ``config.method``.

    Args:
        instance: the problem.
        config: the settings (default :class:`RunConfig`).
        policy: the base policy; built from ``config.policy`` when ``None``. Either way it
            gets ``config.seed`` through its optional ``reseed`` hook (a seed fixed at
            construction wins), and its first output is checked (:class:`PolicyError`).
        detector: the deadlock detector (``llmdr`` only); built from ``config.detector`` when ``None``.
        resolver: the resolution strategy (default :class:`StrategizedPibt` with the config's
            settings and seed); it is reset before the episode, and its ``settings()`` are recorded.
        semantics: the environment's rules, ``dhc`` or ``pogema`` (see :data:`llmdr.results.SEMANTICS`);
            given, it replaces ``config.semantics`` (recorded with the result).

    Returns:
        The episode's result and trajectory. For EPH's ensemble (the policy spec ``eph:ensemble=1``,
        or an :class:`~llmdr.learned.eph_ensemble.EphEnsemble` passed as ``policy``): the winning
        member's, with every member in ``result.extra["ensemble"]`` and the time of all members as
        ``result.wall_time``.
    """
    config = config or RunConfig()
    if semantics is not None:
        config = replace(config, semantics=semantics)
    method = make_method(config, detector, resolver)
    record = {}
    if method.uses_policy:
        passed = policy is not None
        policy = policy if policy is not None else make_policy(config.policy)
        if isinstance(policy, EphEnsemble):
            member_detector = detector if detector is not None else getattr(method, "detector", None)
            return _run_ensemble(instance, config, policy, passed, member_detector, resolver)
        apply_seed(policy, config.seed)  # built or passed in: the run's seed, unless the policy fixed its own
        record["policy"] = {**policy_record(config.policy, policy), "passed_as_object": passed}
        config = replace(config, policy=resolved_policy_spec(config.policy, policy))
    return run_with(instance, config, method, policy, record)


def _run_ensemble(instance: Instance, config: RunConfig, ensemble: EphEnsemble, passed: bool,
                  detector: DeadlockDetector | None, resolver: Resolver | None) -> Episode:
    """Every member of ``ensemble`` through :func:`run_episode` (one detector and resolver for all), the best kept."""
    record = {"policy": {**policy_record(config.policy, ensemble), "passed_as_object": passed}}

    def run_member(member_config: RunConfig, member: Policy) -> Episode:
        return run_episode(instance, member_config, member, detector, resolver)

    return run_ensemble(instance, config, ensemble, run_member, record)
