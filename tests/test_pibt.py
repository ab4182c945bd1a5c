import numpy as np
import pytest

from llmdr import Action, Grid, validate_paths
from llmdr.distances import neighbour_table
from llmdr.pibt import PibtFailure, pibt_step

A = Action


def flat(grid, cells):
    return np.array([r * grid.width + c for r, c in cells], dtype=np.int64)


def cells(grid, fl):
    return [list(divmod(int(v), grid.width)) for v in fl]


def check_step(grid, before, after):
    validate_paths(grid, before, before, [[b, a] for b, a in zip(before, after)])


def test_priority_inheritance_pushes_a_lower_agent_out_of_the_way():
    grid = Grid.from_rows(["....", "@@.@"])
    nb = neighbour_table(grid)
    cur = [[0, 1], [0, 2]]
    # agent 0 (high) wants right into agent 1, who prefers to stay; 1 must inherit and move.
    cand = np.array([[A.RIGHT, A.STAY, A.LEFT, A.UP, A.DOWN], [A.STAY, A.DOWN, A.RIGHT, A.LEFT, A.UP]])
    nxt = pibt_step(nb, flat(grid, cur), np.array([2.0, 1.0]), cand)
    assert cells(grid, nxt) == [[0, 2], [1, 2]]
    check_step(grid, cur, cells(grid, nxt))


def test_backtracking_when_the_pushed_agent_is_stuck():
    # agent 1 sits in a dead end; agent 0 wants its cell, fails back and takes its second choice.
    grid = Grid.from_rows(["...", "@.@", "@@@"])
    nb = neighbour_table(grid)
    cur = [[0, 1], [1, 1]]
    cand = np.array([[A.DOWN, A.RIGHT, A.STAY, A.LEFT, A.UP], [A.STAY, A.UP, A.DOWN, A.LEFT, A.RIGHT]])
    nxt = pibt_step(nb, flat(grid, cur), np.array([2.0, 1.0]), cand)
    # 1 can only go up (into 0's cell): a swap, forbidden; so 0 backtracks to RIGHT.
    assert cells(grid, nxt) == [[0, 2], [1, 1]]


def test_no_swap_between_two_agents_that_want_each_others_cells():
    grid = Grid.from_rows(["..."])
    nb = neighbour_table(grid)
    cur = [[0, 0], [0, 1]]
    cand = np.array([[A.RIGHT, A.STAY], [A.LEFT, A.STAY]])
    nxt = pibt_step(nb, flat(grid, cur), np.array([2.0, 1.0]), cand)
    after = cells(grid, nxt)
    assert after != [[0, 1], [0, 0]]
    check_step(grid, cur, after)


def test_inheritance_chain_and_rotation():
    grid = Grid.from_rows(["..", ".."])
    nb = neighbour_table(grid)
    cur = [[0, 0], [0, 1], [1, 1], [1, 0]]
    cand = np.array([[A.RIGHT], [A.DOWN], [A.LEFT], [A.UP]])
    nxt = pibt_step(nb, flat(grid, cur), np.array([4.0, 3.0, 2.0, 1.0]), cand)
    assert cells(grid, nxt) == [[0, 1], [1, 1], [1, 0], [0, 0]]
    check_step(grid, cur, cells(grid, nxt))


def test_fixed_moves_are_honoured_and_others_make_room():
    grid = Grid.from_rows(["....", "@@.@"])
    nb = neighbour_table(grid)
    cur = [[0, 1], [0, 2]]
    cand = np.array([[A.STAY, A.LEFT, A.UP], [A.STAY, A.DOWN, A.RIGHT]])
    nxt = pibt_step(nb, flat(grid, cur), np.array([1.0, 2.0]), cand, fixed={0: 0 * 4 + 2})
    assert cells(grid, nxt) == [[0, 2], [1, 2]]


def test_impossible_fixed_move_raises():
    grid = Grid.from_rows(["..", "@@"])
    nb = neighbour_table(grid)
    cur = [[0, 0], [0, 1]]
    cand = np.array([[A.STAY], [A.STAY]])
    with pytest.raises(PibtFailure):
        pibt_step(nb, flat(grid, cur), np.array([1.0, 2.0]), cand, fixed={0: 1})


def test_blocked_candidates_are_skipped():
    grid = Grid.from_rows([".@", ".."])
    nb = neighbour_table(grid)
    nxt = pibt_step(nb, flat(grid, [[0, 0]]), np.array([1.0]), np.array([[A.RIGHT, A.UP, A.DOWN]]))
    assert cells(grid, nxt) == [[1, 0]]


def test_a_push_chain_longer_than_the_recursion_limit_needs_no_recursion():
    import sys

    from llmdr.env import Env
    from llmdr.grid import Grid
    from llmdr.instance import make_instance

    width = 3001
    inst = make_instance(Grid(np.zeros((1, width), dtype=bool)), [(0, c) for c in range(1, width)],
                         [(0, c - 1) for c in range(1, width)], max_steps=10)
    env = Env(inst)
    limit = sys.getrecursionlimit()
    prio = np.arange(width - 1, dtype=float)  # the last agent first: it pushes everyone ahead of it
    left_first = np.tile([3, 0, 1, 2, 4], (width - 1, 1))
    nxt = pibt_step(env.neighbours, env.flat_positions, prio, left_first)
    assert (nxt == env.flat_positions - 1).all()
    assert sys.getrecursionlimit() == limit


@pytest.mark.parametrize("density", [0.1, 0.4, 0.8])
def test_the_uncontested_prepass_changes_no_move(monkeypatch, density):
    """Settling uncontested agents first gives PIBT's exact moves (random orders, pinned moves too)."""
    import llmdr.pibt as pibt
    from llmdr import random_map

    grid = random_map(24, 24, 0.2, seed=3)
    nb = neighbour_table(grid)
    free = np.nonzero(~grid.obstacles.reshape(-1))[0]
    rng = np.random.default_rng(7)
    prepass = pibt.PREPASS_AGENTS
    for trial in range(30):
        cur = rng.choice(free, size=max(prepass, int(density * len(free))), replace=False)
        prio = rng.random(len(cur))
        cand = np.argsort(rng.random((len(cur), 5)), axis=1)[:, : 1 + trial % 5]
        fixed = {}
        if trial % 3 == 0:  # pin one agent to a free neighbour cell (or its own)
            k = int(rng.integers(len(cur)))
            fixed = {k: int(next((c for c in nb[cur[k]][1:] if c >= 0 and c not in cur), cur[k]))}
        outcomes = []
        for threshold in (prepass, 10**9):
            monkeypatch.setattr(pibt, "PREPASS_AGENTS", threshold)
            try:
                outcomes.append(pibt_step(nb, cur, prio, cand, fixed=fixed).tolist())
            except PibtFailure:
                outcomes.append("failure")
        assert outcomes[0] == outcomes[1]


def test_the_compiled_step_makes_the_same_moves_as_the_python_search(monkeypatch) -> None:
    """``llmdr._lacam.pibt_step`` against ``_Search``: 150 random steps (2-120 agents, random
    priorities and preferences, some with fixed moves), identical moves or the same failure."""
    import llmdr.pibt as pibt_module
    from llmdr import Env, native, random_instance, random_map
    from llmdr.pibt import PibtFailure

    if native.MODULE is None:
        pytest.skip("llmdr._lacam is not built (no C compiler at install time)")
    rng = np.random.default_rng(0)
    failures = 0
    for trial in range(150):
        env = Env(random_instance(random_map(20, 20, 0.25, seed=trial), int(rng.integers(2, 120)), seed=trial,
                                  max_steps=50))
        cur, n = env.flat_positions, env.num_agents
        prio, cand = rng.random(n), np.argsort(rng.random((n, 5)), axis=1)
        fixed = {}
        if trial % 3 == 0:
            for a in rng.choice(n, size=min(12, n), replace=False):
                nb = env.neighbours[cur[a]]
                fixed[int(a)] = int(rng.choice(nb[nb >= 0]))
        outcomes = []
        for impl in ("compiled", "python"):
            monkeypatch.setenv("LLMDR_PIBT", impl)
            assert pibt_module.compiled() == (impl == "compiled")
            try:
                outcomes.append(pibt_step(env.neighbours, cur, prio, cand, fixed or None).tolist())
            except PibtFailure as exc:
                outcomes.append(str(exc))
        assert outcomes[0] == outcomes[1], trial
        failures += isinstance(outcomes[0], str)
    assert 0 < failures < 150  # both outcomes were exercised
