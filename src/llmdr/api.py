"""Running an episode from a configuration: build what the config names, then run the core loop.

:func:`run_episode` is the library's main entry point. Objects passed in are used as they
are; whatever is missing is built from the config's spec strings by :mod:`llmdr.registry`.
The result's config records what actually ran (the policy's resolved spec with its seed
and temperature, the detector's spec, the resolver's settings).
"""

from __future__ import annotations

from dataclasses import replace

from llmdr.detection import DeadlockDetector
from llmdr.instance import Instance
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
        The episode's result and trajectory.
    """
    config = config or RunConfig()
    if semantics is not None:
        config = replace(config, semantics=semantics)
    method = make_method(config, detector, resolver)
    record = {}
    if method.uses_policy:
        passed = policy is not None
        policy = policy if policy is not None else make_policy(config.policy)
        apply_seed(policy, config.seed)  # built or passed in: the run's seed, unless the policy fixed its own
        record["policy"] = {**policy_record(config.policy, policy), "passed_as_object": passed}
        config = replace(config, policy=resolved_policy_spec(config.policy, policy))
    return run_with(instance, config, method, policy, record)
