"""EPH's ensemble (Tang et al., IROS 2024): whole episodes under several trick settings, the best one kept.

``--policy eph:ensemble=1`` (or ``eph:CKPT,ensemble=1``, ``eph:PATH.onnx,ensemble=1``) runs the episode
once per member of EPH's published ensemble, each member the same network with its own
:class:`~llmdr.learned.eph_tricks.EphTricks`, under the same :class:`~llmdr.results.RunConfig` otherwise
(method, seed, step limit: ``base``, ``llmdr`` and every other method that uses a policy), validates
every member's trajectory and returns the winner's episode. An ensemble costs one episode per member:
the returned result's ``wall_time`` is the time of all of them (and their validation).

What the published code does (ai4co/eph-mapf, read with the search tools):

* ``test.py`` (``test_instance``): with ``config.ensemble`` set, ``test_one_case`` runs once per member
  tuple ``(use_stepinfer_method, astar_type, active_agent_radius, use_aep, aep_astar_type)``; the
  winner is ``argmin`` of the steps with every unsuccessful member's steps set to ``1e6``: the
  successful member with the fewest steps (the makespan), the first in the list on a tie; when no
  member succeeds every entry is ``1e6`` and ``argmin`` returns the *first member* (the code's
  comment says "if not success, then most steps"; the code does not do that, and we follow the
  code). Sum of costs, arrivals and communications are logged per member but play no part. Each
  member also has a 5-minute timeout (``configs/common/test.py``, ``test_timeout``), counted as a
  failure; llmdr has no such timeout, a member runs to the step limit.
* ``src/environment.py`` (``step_infer``, ``conflict_checker``, ``advanced_escape_policy``): with
  ``use_stepinfer_method`` the Q-values' conflicts are always re-decided by value (our ``tie_break``);
  ``astar_type`` ``None`` is no hybrid guidance, ``1``/``2``/``3`` hybrid guidance with all agents /
  finished agents / no agent as obstacles (our ``hybrid_astar`` ``agents``/``finished``/``none``) within
  ``active_agent_radius`` (our ``active_radius``); ``use_aep`` is the advanced escape policy (our
  ``escape``) with ``aep_astar_type`` as its obstacles (our ``escape_astar``). Without
  ``use_stepinfer_method`` the network's greedy actions go to the plain step: EPH*.
* ``configs/eph-sacha.py`` (MovingAI maps: den312d and warehouse, the maps of the LLMDR paper's
  Table 1): 15 members, :data:`MOVINGAI_MEMBERS`, the list ``ensemble=1`` (or ``ensemble=movingai``) runs.
* ``configs/eph.py`` (random 40x40 and 80x80 maps, density 0.3): 22 members, :data:`RANDOM_MEMBERS`,
  run by ``ensemble=random``.

``ensemble=0`` is the network alone (no ensemble); ``ensemble`` together with trick options
(``full``, ``tie_break``, ``hybrid``, ...) is refused: the ensemble sets the tricks itself.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.eph_tricks import EPH_OPTION_NAMES, EphTricks, eph_tricks_options
from llmdr.policies import Policy
from llmdr.results import RunConfig
from llmdr.runner import Episode
from llmdr.specs import SpecError, format_options, parse_options
from llmdr.types import FloatArray
from llmdr.validator import validate_trajectory

Published = tuple[bool, int | None, int | None, bool, int | None]
"""A published member: ``(use_stepinfer_method, astar_type, active_agent_radius, use_aep, aep_astar_type)``."""

_ASTAR = {1: "agents", 2: "finished", 3: "none"}  # EPH's astar_type -> EphTricks' kind

# configs/eph-sacha.py: the ensemble published for den312d and warehouse.
MOVINGAI_MEMBERS: tuple[Published, ...] = (
    (False, None, None, False, None), (True, None, 4, False, None),
    (True, 1, 3, False, None), (True, 1, 4, False, None), (True, 2, 3, False, None), (True, 2, 4, False, None),
    (True, None, 4, True, 1), (True, None, 4, True, 2), (True, None, 4, True, 3),
    (True, 1, 3, True, 1), (True, 1, 4, True, 1), (True, 2, 3, True, 2), (True, 2, 4, True, 2),
    (True, 3, 3, True, 3), (True, 3, 4, True, 3),
)

# configs/eph.py: the ensemble published for random maps.
RANDOM_MEMBERS: tuple[Published, ...] = (
    (False, None, None, False, None), (True, None, 4, False, None),
    *((True, 1, r, False, None) for r in (2, 3, 4, 5)), *((True, 2, r, False, None) for r in (2, 3, 4, 5)),
    *((True, 1, r, True, 1) for r in (2, 3, 4, 5)), *((True, 2, r, True, 2) for r in (2, 3, 4, 5)),
    *((True, 3, r, True, 3) for r in (2, 3, 4, 5)),
)

ENSEMBLES: dict[str, tuple[Published, ...]] = {"movingai": MOVINGAI_MEMBERS, "random": RANDOM_MEMBERS}
ENSEMBLE_SOURCES = {"movingai": "ai4co/eph-mapf configs/eph-sacha.py", "random": "ai4co/eph-mapf configs/eph.py"}
WINNER_RULE = ("the successful member with the fewest steps, the first in the list on a tie; "
               "the first member when none succeeds (ai4co/eph-mapf test.py)")

MemberRunner = Callable[[RunConfig, Policy], Episode]
"""Runs one member's episode: ``(config with the member's policy spec, the member's policy) -> Episode``."""


def published_tricks(member: Published) -> EphTricks:
    """The :class:`EphTricks` of a published member tuple (see the module docstring)."""
    stepinfer, astar, radius, aep, aep_astar = member
    if not stepinfer:
        return EphTricks()
    return EphTricks(
        tie_break=True, hybrid=astar is not None, active_radius=radius or 4,
        hybrid_astar=_ASTAR[astar] if astar is not None else "finished",
        escape=aep, escape_astar=_ASTAR[aep_astar] if aep and aep_astar is not None else "finished",
    )


def ensemble_members(value: Any) -> str | None:
    """The member list an ``ensemble=`` value names: ``1`` -> ``movingai``, a list's name, ``0`` -> ``None`` (off).

    Raises:
        PolicyError: any other value.
    """
    if value in (0, 1) and not isinstance(value, float):
        return "movingai" if value == 1 else None
    if value in ENSEMBLES:
        return str(value)
    raise PolicyError(f"eph: ensemble must be 0, 1 or one of {', '.join(ENSEMBLES)}, got {value!r}")


def split_ensemble(arg: str) -> tuple[str, str | None]:
    """``eph``'s ARG without its ``ensemble=`` option, and the member list it names (``None``: no ensemble).

    ``"ensemble=1"`` -> ``("", "movingai")``; ``"ck.pth,ensemble=random,selective=0"`` ->
    ``("ck.pth,selective=0", "random")``; without the option, ``(arg, None)``.

    Raises:
        PolicyError: a bad ``ensemble=`` value, or trick options given with it.
    """
    first, _, rest = arg.partition(",")
    path = "" if "=" in first else first.strip()
    try:
        options = parse_options(rest if path else arg)
    except SpecError as exc:
        raise PolicyError(f"eph: {exc}") from exc
    if "ensemble" not in options:
        return arg, None
    members = ensemble_members(options.pop("ensemble"))
    tricks = sorted(set(options) & (set(EPH_OPTION_NAMES) - {"selective"}))
    if members is not None and tricks:
        raise PolicyError(f"eph: ensemble={members} runs EPH's published trick settings; it cannot be combined "
                          f"with trick options {tricks} (drop them, or drop ensemble)")
    return ",".join(filter(None, (path, format_options(options)))), members


def member_spec(base_spec: str, tricks: EphTricks) -> str:
    """The policy spec of one member: ``base_spec`` (``eph``, ``eph:CKPT``) with the member's trick options."""
    options = format_options(eph_tricks_options(tricks))
    if not options:
        return base_spec
    return f"{base_spec}{',' if ':' in base_spec else ':'}{options}"


def _trick_name(name: str, tricks: EphTricks) -> str:
    """``name`` with EPH* (the network alone) said as EPH when some trick is on."""
    return name.replace("EPH*", "EPH", 1).replace("eph*", "eph", 1) if tricks.any else name


def with_tricks(base: Policy, tricks: EphTricks) -> Policy:
    """A copy of the EPH policy ``base`` that shares its network and runs ``tricks``.

    Raises:
        PolicyError: ``base`` is not an EPH policy (it has no ``tricks``).
    """
    if not isinstance(getattr(base, "tricks", None), EphTricks):
        raise PolicyError(f"{base.name}: EPH's ensemble needs an EPH policy, this one has no tricks")
    member = copy.copy(base)
    member.tricks = tricks  # type: ignore[attr-defined]
    member.name = _trick_name(base.name, tricks)
    member.set_state(None)
    return member


class EphEnsemble:
    """EPH's ensemble, what ``make_policy("eph:ensemble=1")`` returns: members that each run whole episodes.

    It is not a step policy: :func:`llmdr.run_episode` runs it through :func:`run_ensemble`; its step
    methods raise :class:`PolicyError`.

    Args:
        base: the EPH policy without tricks (EPH*); every member shares its network.
        base_spec: its spec (``eph``, ``eph:CKPT``); a member's spec adds the member's trick options.
        members: the name of the published member list (a key of :data:`ENSEMBLES`).
    """

    def __init__(self, base: Policy, base_spec: str, members: str = "movingai") -> None:
        self.base_spec, self.members = base_spec, members
        self.published = ENSEMBLES[members]
        self.tricks = tuple(published_tricks(m) for m in self.published)
        self.policies = tuple(with_tricks(base, t) for t in self.tricks)
        self.specs = tuple(member_spec(base_spec, t) for t in self.tricks)
        self.name = f"{_trick_name(base.name, EphTricks(tie_break=True))}, ensemble of {len(self.tricks)} trick settings"

    def __len__(self) -> int:
        return len(self.tricks)

    def _not_a_step_policy(self) -> PolicyError:
        return PolicyError(f"{self.name}: EPH's ensemble runs whole episodes, one per member; "
                           "run it with llmdr.run_episode (or llmdr.learned.eph_ensemble.run_ensemble)")

    def reset(self, instance: Instance) -> None:
        raise self._not_a_step_policy()

    def action_probs(self, env: Env) -> FloatArray:
        raise self._not_a_step_policy()

    def get_state(self) -> Any:
        raise self._not_a_step_policy()

    def set_state(self, state: Any) -> None:
        raise self._not_a_step_policy()


def pick_winner(outcomes: list[tuple[bool, int]]) -> int:
    """The index of the winning member by EPH's published rule (:data:`WINNER_RULE`).

    Args:
        outcomes: each member's ``(success, steps)``, in the member list's order.

    Returns:
        The first successful member with the fewest steps; ``0`` when none succeeded.
    """
    if not outcomes:
        raise ValueError("an ensemble needs at least one member")
    successful = [(steps, i) for i, (success, steps) in enumerate(outcomes) if success]
    return min(successful)[1] if successful else 0


def run_ensemble(instance: Instance, config: RunConfig, ensemble: EphEnsemble, run_member: MemberRunner,
                 record: dict[str, Any] | None = None) -> Episode:
    """Run every member of ``ensemble`` on ``instance`` and return the winner's episode.

    Args:
        instance: the problem.
        config: the settings; each member runs with ``config.policy`` replaced by its own spec.
        ensemble: the members.
        run_member: runs one member's episode (:func:`llmdr.run_episode` with the same detector and
            resolver: that is what ``run_episode`` passes for an ensemble spec).
        record: extra facts for ``result.extra`` (the ensemble's policy record).

    Returns:
        The winner's episode; its ``result.wall_time`` is the time of all members, its
        ``result.extra["ensemble"]`` lists every member's spec, success, steps, sum of costs and
        wall time and names the winner, and its trajectory's config has ``config.policy``.

    Raises:
        SolutionError: a member's trajectory breaks a rule (it is validated before the pick).
    """
    t0 = time.perf_counter()
    episodes = []
    for spec, policy in zip(ensemble.specs, ensemble.policies):
        episode = run_member(replace(config, policy=spec), policy)
        validate_trajectory(episode.trajectory.to_dict())
        episodes.append(episode)
    winner = pick_winner([(e.result.success, e.result.steps) for e in episodes])
    return _ensemble_episode(config, ensemble, episodes, winner, time.perf_counter() - t0, record or {})


def ensemble_record(ensemble: EphEnsemble, episodes: list[Episode], winner: int) -> dict[str, Any]:
    """``result.extra["ensemble"]``: the list, the rule, every member's outcome and the winner."""
    members = [
        {"spec": spec, "published": list(published), "success": e.result.success, "steps": e.result.steps,
         "sum_of_costs": e.result.sum_of_costs, "isr": e.result.isr, "wall_time": e.result.wall_time}
        for spec, published, e in zip(ensemble.specs, ensemble.published, episodes)
    ]
    return {"members_list": ensemble.members, "source": ENSEMBLE_SOURCES[ensemble.members], "rule": WINNER_RULE,
            "members": members, "winner": winner, "winner_spec": ensemble.specs[winner],
            "episodes_run": len(episodes)}


def _ensemble_episode(config: RunConfig, ensemble: EphEnsemble, episodes: list[Episode], winner: int, wall: float,
                      record: dict[str, Any]) -> Episode:
    """The winner's episode, re-labelled as the ensemble's: total wall time, the ensemble's record and spec."""
    best = episodes[winner]
    extra = {**best.result.extra, **record, "ensemble": ensemble_record(ensemble, episodes, winner)}
    result = replace(best.result, wall_time=wall, extra=extra)
    trajectory = replace(best.trajectory, config={**best.trajectory.config, "policy": config.policy},
                         result=result.to_dict())
    return Episode(result, trajectory, best.deciders)
