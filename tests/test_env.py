import numpy as np
import pytest

from llmdr import Action, Env, Grid, make_instance
from llmdr.env import resolve_conflicts
from llmdr.native import MODULE

A = Action


@pytest.fixture(autouse=True, params=["compiled", "python"])
def step_rules(request, monkeypatch):
    """Every rule below holds for the compiled step rules and for their NumPy twin (``LLMDR_STEP=python``)."""
    if request.param == "python":
        monkeypatch.setenv("LLMDR_STEP", "python")
    elif MODULE is None:
        pytest.skip("the compiled module is not built")
    return request.param


def env_for(rows, starts, goals):
    return Env(make_instance(Grid.from_rows(rows), starts, goals))


def test_move_into_obstacle_or_off_map_becomes_stay():
    env = env_for([".@", ".."], [[0, 0]], [[1, 1]])
    env.step(np.array([A.RIGHT]))
    assert env.positions.tolist() == [[0, 0]]
    env.step(np.array([A.UP]))
    assert env.positions.tolist() == [[0, 0]]
    env.step(np.array([A.DOWN]))
    assert env.positions.tolist() == [[1, 0]]
    assert env.step_count == 3


def test_swap_makes_both_stay():
    env = env_for(["..."], [[0, 0], [0, 1]], [[0, 1], [0, 0]])
    env.step(np.array([A.RIGHT, A.LEFT]))
    assert env.positions.tolist() == [[0, 0], [0, 1]]


def test_vertex_conflict_lowest_index_moves():
    env = env_for(["...", "..."], [[0, 0], [0, 2], [1, 1]], [[1, 0], [1, 2], [0, 0]])
    env.step(np.array([A.RIGHT, A.LEFT, A.UP]))  # all three want (0, 1)
    assert env.positions.tolist() == [[0, 1], [0, 2], [1, 1]]


def test_moving_into_a_staying_agent_stays():
    env = env_for(["..."], [[0, 0], [0, 1]], [[0, 2], [0, 0]])
    env.step(np.array([A.RIGHT, A.STAY]))
    assert env.positions.tolist() == [[0, 0], [0, 1]]


def test_staying_agent_keeps_its_cell_against_lower_index_movers():
    # agents 0 and 1 both move into (0, 1), where agent 2 stays: the lowest-index rule does
    # not apply, the staying agent keeps its cell and both movers stay.
    env = env_for(["..."], [[0, 0], [0, 2], [0, 1]], [[0, 2], [0, 0], [0, 1]])
    env.step(np.array([A.RIGHT, A.LEFT, A.STAY]))
    assert env.positions.tolist() == [[0, 0], [0, 2], [0, 1]]


def test_conflicts_propagate_along_a_chain():
    # 0 follows 1, 1 follows 2, 2 is blocked by the wall: nobody moves.
    env = env_for(["...@"], [[0, 0], [0, 1], [0, 2]], [[0, 1], [0, 2], [0, 0]])
    env.step(np.array([A.RIGHT, A.RIGHT, A.RIGHT]))
    assert env.positions.tolist() == [[0, 0], [0, 1], [0, 2]]


def test_following_is_allowed():
    env = env_for(["...."], [[0, 0], [0, 1]], [[0, 2], [0, 3]])
    env.step(np.array([A.RIGHT, A.RIGHT]))
    assert env.positions.tolist() == [[0, 1], [0, 2]]


def test_follower_of_a_vertex_loser_also_stays():
    # 0 and 1 both want (0, 1): 0 wins (lower index), 1 stays; 2 follows 1 and must stay too.
    env = env_for(["...", "..."], [[0, 0], [1, 1], [1, 2]], [[1, 0], [0, 0], [0, 2]])
    env.step(np.array([A.RIGHT, A.UP, A.LEFT]))
    assert env.positions.tolist() == [[0, 1], [1, 1], [1, 2]]


def test_rotation_of_four_is_allowed():
    env = env_for(["..", ".."], [[0, 0], [0, 1], [1, 1], [1, 0]], [[0, 1], [1, 1], [1, 0], [0, 0]])
    env.step(np.array([A.RIGHT, A.DOWN, A.LEFT, A.UP]))
    assert env.positions.tolist() == [[0, 1], [1, 1], [1, 0], [0, 0]]
    assert env.done()


def test_agents_may_leave_their_goals_and_snapshot_restores():
    env = env_for(["..."], [[0, 0]], [[0, 0]])
    assert env.done()
    snap = env.snapshot()
    env.step(np.array([A.RIGHT]))
    assert not env.done() and env.positions.tolist() == [[0, 1]]
    env.restore(snap)
    assert env.done() and env.step_count == 0
    env.step(np.array([A.RIGHT]))
    assert snap.positions.tolist() == [[0, 0]]


def test_move_to_rejects_conflicting_moves():
    env = env_for(["..."], [[0, 0], [0, 1]], [[0, 1], [0, 0]])
    with pytest.raises(Exception, match="cannot move"):
        env.move_to(np.array([1, 0]))  # a swap


def test_the_compiled_step_rules_equal_the_numpy_twin_on_crowded_random_steps(step_rules):
    if step_rules == "python":
        pytest.skip("compares the two paths once")
    rng = np.random.default_rng(0)
    cells = 30
    scratch = np.full(2 * cells, -1, dtype=np.int32)
    for _ in range(3000):
        n = int(rng.integers(1, 25))
        current = rng.choice(cells, size=n, replace=False)
        proposed = np.where(rng.random(n) < 0.7, rng.integers(0, cells, size=n), current)
        proposed[: n // 3] = np.roll(current, 1)[: n // 3]  # followers, cycles and swaps
        compiled = resolve_conflicts(current, proposed, cells, scratch)
        twin = resolve_conflicts(current, proposed, cells)
        assert compiled.tolist() == twin.tolist()
        assert (scratch == -1).all()
    with pytest.raises(ValueError, match="outside the map"):
        resolve_conflicts(np.array([0]), np.array([cells]), cells, scratch)
