"""The PIBT imitation expert: ties in ``Action`` order, or drawn at random (``pibt-random``)."""

from __future__ import annotations

import numpy as np
import pytest

from llmdr import Action, Env, Grid, Instance, make_instance, random_instance, random_map, validate_paths
from llmdr.env import EnvSnapshot
from llmdr.learned.expert import EXPERTS, PibtExpert, make_expert


def corner_instance() -> Instance:
    """One agent two cells below and two right of its goal: ``up`` and ``left`` shorten its way alike."""
    return make_instance(Grid.from_rows(["....."] * 5), [(2, 2)], [(0, 0)])


def labels_over_steps(expert: PibtExpert, steps: int) -> list[int]:
    """The expert's action at the same state, asked at steps ``0..steps-1``."""
    env = Env(corner_instance())
    expert.reset(env)
    start = env.positions.copy()
    out = []
    for t in range(steps):
        env.restore(EnvSnapshot(start.copy(), t))
        out.append(int(expert.actions(env)[0]))
    return out


def test_ordered_ties_always_take_the_first_shortening_action() -> None:
    assert set(labels_over_steps(PibtExpert(), 40)) == {Action.UP}


def test_random_ties_split_between_the_shortening_actions() -> None:
    labels = labels_over_steps(PibtExpert(random_ties=True), 200)
    assert set(labels) == {Action.UP, Action.LEFT}  # never a longer move, never a stay
    assert 60 <= labels.count(Action.UP) <= 140


def test_random_ties_are_a_function_of_seed_episode_and_step() -> None:
    first = labels_over_steps(PibtExpert(seed=3, random_ties=True), 50)
    assert labels_over_steps(PibtExpert(seed=3, random_ties=True), 50) == first
    assert labels_over_steps(PibtExpert(seed=4, random_ties=True), 50) != first


@pytest.mark.parametrize("name", EXPERTS[:2])
def test_the_pibt_experts_moves_are_legal_and_reach_the_goals(name: str) -> None:
    inst = random_instance(random_map(20, 20, 0.15, seed=2), 24, seed=5, max_steps=200)
    env = Env(inst)
    expert = make_expert(name, seed=1)
    expert.reset(env)
    paths = [env.positions.copy()]
    while not env.done() and env.step_count < inst.max_steps:
        env.move_to(expert.next_cells(env))
        paths.append(env.positions.copy())
    validate_paths(inst.grid, inst.starts, inst.goals, np.stack(paths, axis=1), success=True)


def test_the_model_card_describes_every_expert() -> None:
    from llmdr.learned.card import expert_line

    lines = {name: expert_line(name) for name in (*EXPERTS, "pibt-random:0.5")}
    assert len(set(lines.values())) == len(lines)
    assert "probability 0.5" in lines["pibt-random:0.5"] and "`Action` order" in lines["pibt"]
    assert "no agent stands on" in lines["pibt-free"] and "random" not in lines["pibt-free"]


def test_a_tie_probability_mixes_ordered_and_random_ties() -> None:
    labels = labels_over_steps(make_expert("pibt-random:0.5"), 400)
    assert set(labels) == {Action.UP, Action.LEFT}
    assert 240 <= labels.count(Action.UP) <= 360  # 3 : 1 expected: half the steps in order, half at random
    assert labels_over_steps(make_expert("pibt-random:0"), 40) == labels_over_steps(make_expert("pibt"), 40)


@pytest.mark.parametrize("name", ["pibt-random:1.5", "pibt-random:x", "pibt-sorted"])
def test_a_bad_expert_name_is_refused(name: str) -> None:
    with pytest.raises(ValueError, match="pibt-random"):
        make_expert(name)


def test_benchmarks_expert_ties_runs_an_expert_as_a_policy_that_rolls_back() -> None:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import expert_ties

    from llmdr import run_episode, validate_trajectory
    from policy_helpers import assert_rollback_reproduces

    inst = random_instance(random_map(16, 16, 0.1, seed=3), 12, seed=4, max_steps=128)
    assert_rollback_reproduces(expert_ties.ExpertPolicy("pibt-random"), inst, warm=3, steps=5)
    for method in expert_ties.METHODS.values():
        episode = run_episode(inst, method, policy=expert_ties.ExpertPolicy("pibt-random"))
        validate_trajectory(episode.trajectory.to_dict())
        assert episode.result.success
    with pytest.raises(SystemExit, match="only the PIBT experts"):
        expert_ties.ExpertPolicy("lacam")


def test_free_first_takes_the_equally_short_move_into_a_free_cell() -> None:
    inst = make_instance(Grid.from_rows(["....."] * 5), [(2, 2), (1, 2)], [(0, 0), (1, 2)])  # agent 1 parked above
    for name, first in (("pibt", Action.UP), ("pibt-free", Action.LEFT)):
        env = Env(inst)
        expert = make_expert(name)
        expert.reset(env)
        assert int(expert.actions(env)[0]) == first
