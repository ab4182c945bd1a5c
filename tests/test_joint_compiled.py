"""The compiled local joint search (``llmdr._lacam.joint_search``) against its NumPy twin in llmdr.joint."""

from __future__ import annotations

import numpy as np
import pytest

from llmdr import Env, native, random_instance, random_map, warehouse_map
from llmdr.joint import compiled, joint_plan

needs_extension = pytest.mark.skipif(native.MODULE is None, reason="llmdr._lacam is not built (no C compiler at install time)")

Outcome = tuple[list[list[int]] | None, int | None]  # the plan, the generator's next draw

LIMITS: tuple[dict[str, int], ...] = ({}, {"budget": 40}, {"patience": 1}, {"max_depth": 3}, {"radius": 3})  # the early stops, one at a time


def _knot(env: Env, rng: np.random.Generator, size: int) -> list[int]:
    """A random agent and its ``size - 1`` nearest others (Manhattan distance): a crowded knot."""
    first = int(rng.integers(env.num_agents))
    gap = np.abs(env.positions - env.positions[first]).sum(axis=1)
    return [int(a) for a in np.argsort(gap, kind="stable")[:size]]


def _both(env: Env, knot: list[int], kwargs: dict[str, int], seed: int | None, monkeypatch) -> list[Outcome]:
    """The plan of each implementation and, with a seed, the generator's next draw after it."""
    outcomes: list[Outcome] = []
    for impl in ("compiled", "python"):
        monkeypatch.setenv("LLMDR_JOINT", impl)
        assert compiled() == (impl == "compiled")
        rng = None if seed is None else np.random.default_rng(seed)
        plan = joint_plan(env, knot, rng=rng, **kwargs)
        outcomes.append((None if plan is None else plan.tolist(), None if rng is None else int(rng.integers(2**62))))
    return outcomes


@needs_extension
def test_the_compiled_joint_search_makes_the_same_plans_and_draws_as_the_numpy_search(monkeypatch) -> None:
    """300 random knots of 2 and 3 agents (warehouse and random maps, other agents as obstacles, each
    early stop, with and without a seeded generator): identical plans and the generator left in the
    same state."""
    rng = np.random.default_rng(12)
    grids = [warehouse_map(), random_map(16, 16, 0.2, seed=1), random_map(24, 24, 0.3, seed=2)]
    solved = differ = 0
    for trial in range(300):
        grid = grids[trial % len(grids)]
        if trial % 25 == 0:
            env = Env(random_instance(grid, int(rng.integers(6, 40)), seed=trial, max_steps=100))
        knot = _knot(env, rng, 2 + trial % 2)
        seed = None if trial % 3 == 0 else trial
        outcomes = _both(env, knot, LIMITS[trial % len(LIMITS)], seed, monkeypatch)
        assert outcomes[0] == outcomes[1], (trial, knot)
        solved += outcomes[0][0] is not None
        first = joint_plan(env, knot, rng=None, **LIMITS[trial % len(LIMITS)])
        differ += seed is not None and first is not None and outcomes[0][0] != first.tolist()
    assert 100 < solved < 300  # plans and no-plans were both compared
    assert differ > 0  # the seeded tie-break picked other plans than the first in state order


@needs_extension
def test_the_compiled_joint_search_rejects_a_table_or_parent_of_the_wrong_shape() -> None:
    """Mismatched inputs raise ValueError naming the problem instead of reading out of bounds."""
    assert native.MODULE is not None
    table = np.array([[0, -1, 1, -1, -1], [1, 0, -1, -1, -1]], dtype=np.int64)  # two cells, one passage
    dist = np.array([[1, 0], [0, 1]], dtype=np.int64)
    parent = np.full(4, -1, dtype=np.int64)
    counts, ties = native.MODULE.joint_search(table, dist, 2, parent, 40, 24, 6000)  # agent 0 on cell 0, 1 on 1
    assert (counts, np.frombuffer(ties, dtype=np.int64).tolist()) == ([], [])  # a swap is the only move: none
    with pytest.raises(ValueError, match="shapes of table and dist disagree"):
        native.MODULE.joint_search(table, dist.reshape(-1)[:3].copy(), 2, parent, 40, 24, 6000)
    with pytest.raises(ValueError, match="parent must hold M \\*\\* n states"):
        native.MODULE.joint_search(table, dist, 2, parent[:3].copy(), 40, 24, 6000)
    with pytest.raises(ValueError, match="a table entry is outside the region"):
        native.MODULE.joint_search(table + 1, dist, 2, parent, 40, 24, 6000)


@needs_extension
def test_under_pogemas_order_both_searches_plan_alike_and_no_agent_follows_a_higher_index(monkeypatch) -> None:
    """POGEMA's rules (``PogemaEnv``): compiled and NumPy searches give the same plans, and no step of a plan
    has an agent entering a cell that a higher-indexed knot agent leaves in that step (POGEMA would make it
    wait), so the priority step replays every plan as it is."""
    from llmdr.env import PogemaEnv

    rng = np.random.default_rng(5)
    grids = [warehouse_map(), random_map(16, 16, 0.2, seed=1), random_map(24, 24, 0.3, seed=2)]
    solved = 0
    for trial in range(120):
        grid = grids[trial % len(grids)]
        if trial % 20 == 0:
            env = PogemaEnv(random_instance(grid, int(rng.integers(6, 40)), seed=trial, max_steps=100))
        knot = _knot(env, rng, 2 + trial % 2)
        outcomes = _both(env, knot, LIMITS[trial % len(LIMITS)], None if trial % 3 == 0 else trial, monkeypatch)
        assert outcomes[0] == outcomes[1], (trial, knot)
        plan = outcomes[0][0]
        if plan is None:
            continue
        solved += 1
        cells = np.vstack([env.flat_positions[knot], np.array(plan)])
        for before, after in zip(cells[:-1], cells[1:]):
            for i, a in enumerate(knot):
                for k, b in enumerate(knot):
                    follows = after[i] == before[k] and after[k] != before[k]
                    assert not (follows and b > a), (trial, knot, before.tolist(), after.tolist())
        assert not env.cuts_plan(np.array(knot), cells)
    assert solved > 30
