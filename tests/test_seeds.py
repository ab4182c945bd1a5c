"""Seeds reach every random choice: same seed, same trajectory; another seed, another draw."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from llmdr import GreedyPolicy, RunConfig, make_policy, random_instance, random_map, run_episode
from llmdr.env import Env
from llmdr.grid import Grid
from llmdr.instance import make_instance
from llmdr.joint import joint_plan
from llmdr.strategies import StrategizedPibt


def paths(instance, config: RunConfig, **kw) -> np.ndarray:
    return np.array(run_episode(instance, config, **kw).trajectory.paths)


@pytest.fixture(scope="module")
def small():
    return random_instance(random_map(12, 12, 0.1, seed=1), 10, seed=1, max_steps=64)


@pytest.fixture(scope="module")
def crowded():
    return random_instance(random_map(10, 10, 0.2, seed=3), 30, seed=3, max_steps=100)


@pytest.mark.parametrize("method", ["base", "llmdr"])
def test_learned_policy_samples_with_the_run_seed(small, method: str) -> None:
    a, b, c = (paths(small, RunConfig(method, "learned", seed=s)) for s in (4, 4, 5))
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)  # the shipped model samples (temperature 0.5)


def test_greedy_noise_follows_the_run_seed_and_a_spec_seed_wins(small) -> None:
    a, b, c = (paths(small, RunConfig("base", "greedy:noise=0.3", seed=s)) for s in (1, 1, 2))
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)
    pinned = [run_episode(small, RunConfig("base", "greedy:noise=0.3,seed=9", seed=s)) for s in (1, 2)]
    np.testing.assert_array_equal(pinned[0].trajectory.paths, pinned[1].trajectory.paths)
    assert pinned[0].result.extra["policy"] == {
        "spec": "greedy:noise=0.3,seed=9", "resolved": "greedy:noise=0.3,seed=9,temperature=0.5", "name": "greedy",
        "seed": 9, "weights": None, "passed_as_object": False}
    assert pinned[1].trajectory.config["policy"] == "greedy:noise=0.3,seed=9,temperature=0.5"


def test_the_record_names_the_seed_that_ran(small) -> None:
    ep = run_episode(small, RunConfig("base", "learned", seed=3))
    resolved = "learned:seed=3,temperature=0.5"
    from llmdr.registry import policy_fingerprint

    assert ep.result.extra["policy"] == {"spec": "learned", "resolved": resolved, "name": "learned", "seed": 3,
                                         "weights": policy_fingerprint("learned"), "passed_as_object": False}
    assert len(ep.result.extra["policy"]["weights"]) == 12  # the shipped model file's digest
    assert ep.trajectory.result["extra"]["policy"]["resolved"] == resolved
    assert ep.trajectory.config["policy"] == resolved  # the config records what ran


def test_a_policy_object_passed_in_is_reseeded_per_run(small) -> None:
    policy = GreedyPolicy(noise=0.3)
    mine = [paths(small, RunConfig("base", seed=s), policy=policy) for s in (1, 2)]
    built = [paths(small, RunConfig("base", "greedy:noise=0.3", seed=s)) for s in (1, 2)]
    np.testing.assert_array_equal(mine[0], built[0])
    np.testing.assert_array_equal(mine[1], built[1])
    fixed = GreedyPolicy(noise=0.3, seed=1)
    np.testing.assert_array_equal(paths(small, RunConfig("base", seed=2), policy=fixed), built[0])


def test_python_policy_with_a_reseed_hook_gets_the_run_seed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, small) -> None:
    (tmp_path / "seeded_policies.py").write_text(
        "from llmdr import GreedyPolicy\n"
        "seen = []\n"
        "class Recording(GreedyPolicy):\n"
        "    def reseed(self, seed):\n        seen.append(seed)\n        super().reseed(seed)\n"
        "def make():\n    return Recording()\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import seeded_policies

    ep = run_episode(small, RunConfig("base", "python:seeded_policies:make", seed=11))
    assert seeded_policies.seen[-1] == 11 and ep.result.extra["policy"]["seed"] == 11
    assert make_policy("greedy", seed=5).seed == 5 and make_policy("greedy:seed=2", seed=5).seed == 2


def test_pibt_tie_breaks_follow_the_run_seed(crowded) -> None:
    runs = [paths(crowded, RunConfig("pibt", seed=s)) for s in (0, 0, 1)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].shape != runs[2].shape or not np.array_equal(runs[0], runs[2])


def test_resolver_tie_breaks_follow_the_run_seed(crowded) -> None:
    """Greedy without noise is deterministic: only the resolver's tie-breaks can tell seeds apart."""
    runs = [paths(crowded, RunConfig("llmdr", "greedy", seed=s)) for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].shape != runs[2].shape or not np.array_equal(runs[0], runs[2])
    a, b = StrategizedPibt(seed=4), StrategizedPibt(seed=4)
    np.testing.assert_array_equal(a._tie_break(6), b._tie_break(6))
    assert not np.array_equal(a._tie_break(6), StrategizedPibt(seed=5)._tie_break(6))


def test_joint_search_picks_among_equal_plans_with_its_rng() -> None:
    # agent 0's goal is held by agent 2 (not in the knot): the best plan ends next to it, and
    # (0, 1) and (1, 0) are equally good; agent 1 is parked on its goal
    inst = make_instance(Grid.from_rows(["...", "...", "..."]), [[0, 0], [2, 0], [1, 1]], [[1, 1], [2, 0], [2, 2]])
    env = Env(inst)
    plans = [joint_plan(env, [0, 1], rng=np.random.default_rng(s)) for s in range(8)]
    ends = {tuple(divmod(int(p[-1, 0]), 3)) for p in plans if p is not None}
    assert ends == {(0, 1), (1, 0)}
    again = joint_plan(env, [0, 1], rng=np.random.default_rng(3))
    assert again is not None and plans[3] is not None
    np.testing.assert_array_equal(again, plans[3])
    assert joint_plan(env, [0, 1]).tolist() == [[1, 6]]  # type: ignore[union-attr]  # no rng: first in state order


def test_generators_draw_differently_per_seed() -> None:
    assert np.array_equal(random_map(16, 16, 0.2, seed=1).obstacles, random_map(16, 16, 0.2, seed=1).obstacles)
    assert not np.array_equal(random_map(16, 16, 0.2, seed=1).obstacles, random_map(16, 16, 0.2, seed=2).obstacles)
    grid = random_map(16, 16, 0.2, seed=1)
    a, b, c = (random_instance(grid, 12, seed=s) for s in (0, 0, 1))
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)
    assert not np.array_equal(a.starts, c.starts) and not np.array_equal(a.goals, c.goals)
