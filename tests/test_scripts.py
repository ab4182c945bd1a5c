"""Scripts: fixed moves kept as one array advance a step at a time, in the order they were scripted."""

from __future__ import annotations

import numpy as np

from llmdr.scripts import Scripts


def test_scripts_advance_together_and_free_an_agent_when_its_script_ends():
    s = Scripts(6)
    s.add([4, 1], np.array([[10, 20], [11, 21], [12, 21]]))
    s.add([0], np.array([[30]]))
    assert list(s) == [4, 1, 0] and len(s) == 3 and 1 in s and 2 not in s and 99 not in s
    assert s.pending() == 3
    assert sorted(s.remaining_cells().tolist()) == [10, 11, 12, 20, 21, 21, 30]
    agents, cells = s.peek()
    assert agents.tolist() == [4, 1, 0] and cells.tolist() == [10, 20, 30]
    agents, cells = s.pop()
    assert agents.tolist() == [4, 1, 0] and cells.tolist() == [10, 20, 30]
    assert list(s) == [4, 1] and 0 not in s and s.pending() == 2
    assert [c.tolist() for c in s.pop()] == [[4, 1], [11, 21]]
    assert [c.tolist() for c in s.pop()] == [[4, 1], [12, 21]]
    assert len(s) == 0 and not s and s.pending() == 0 and s.remaining_cells().tolist() == []


def test_a_script_with_a_start_ends_with_its_last_move_and_a_rescripted_agent_keeps_its_place():
    s = Scripts(4)
    start = np.array([5, 7, 9])
    plan = np.array([[6, 7, 9], [6, 8, 9], [6, 8, 9]])  # agent 3 never moves: no script
    s.add([2, 0, 3], plan, start=start)
    assert list(s) == [2, 0] and s.pending() == 2
    s.add([1, 2], np.array([[40, 41]]))
    assert list(s) == [2, 0, 1]
    assert [c.tolist() for c in s.pop()] == [[2, 0, 1], [41, 7, 40]]
    assert list(s) == [0] and s.peek()[1].tolist() == [8]


def test_covers_asks_whether_every_given_agent_has_a_script():
    s = Scripts(3)
    s.add([0, 2], np.array([[1, 2]]))
    assert s.covers(np.array([True, False, True])) and not s.covers(np.ones(3, dtype=bool))
    s.clear(3)
    assert not s and s.covers(np.zeros(3, dtype=bool))


def test_scripts_round_trip_through_a_dictionary():
    scripts = {3: [5, 6, 7], 0: [1]}
    s = Scripts.from_dict(scripts, 4)
    assert list(s) == [3, 0] and s.as_dict() == scripts
    s.pop()
    assert s.as_dict() == {3: [6, 7]}


def test_the_version_changes_with_every_change_of_the_scripts():
    s = Scripts(3)
    seen = [s.version]
    s.add([0], np.array([[1], [2]]))
    seen.append(s.version)
    s.pop()
    seen.append(s.version)
    s.clear()
    seen.append(s.version)
    assert len(set(seen)) == len(seen)


def test_a_resolver_that_decides_all_answers_anew_once_the_scripts_change():
    """decides_all is kept for one state and scripts version: dropping the plan at the same state is seen."""
    from llmdr import Env, Grid, make_instance
    from llmdr.strategies import StrategizedPibt

    env = Env(make_instance(Grid.from_rows(["....."]), [[0, 0], [0, 2]], [[0, 1], [0, 3]], max_steps=8))
    resolver = StrategizedPibt()
    assert resolver._plan_everyone(env, stalled=True) and resolver.decides_all(env)
    resolver._scripts.clear(env.num_agents)
    assert not resolver.decides_all(env)


def test_a_way_is_its_agents_own_when_no_other_script_holds_its_cells_or_only_before_the_agent_gets_there():
    s = Scripts(3)
    # agent 0: 10 -> 11 -> 12; agent 1: 20 -> 21 and stays; agent 2: 30 -> 40 -> 11 (a step after agent 0 left it) -> 31
    s.add([0, 1, 2], np.array([[11, 21, 40], [12, 21, 11], [12, 21, 31]]))
    current = np.array([10, 20, 30])
    own, moves = s.own_paths(current)
    assert own.tolist() == [False, True, False]  # cell 11 is held by agents 0 and 2
    assert moves.tolist() == [2, 1, 3]  # steps until each agent's last move
    own, _ = s.own_paths(current, trailing=True)
    assert own.tolist() == [False, True, True]  # agent 2 only follows agent 0 through cell 11; agent 0 leads
    s.pop()
    own, moves = s.own_paths(np.array([11, 21, 40]), trailing=False)
    assert own.tolist() == [False, True, False] and moves.tolist() == [1, 0, 2]


def test_an_agent_whose_cell_now_another_script_enters_later_has_no_way_of_its_own():
    s = Scripts(2)
    s.add([0, 1], np.array([[4, 8], [5, 8]]))  # agent 0: 4 -> 4 -> 5; agent 1: 5 -> 8 -> 8
    own, _ = s.own_paths(np.array([4, 5]), trailing=True)
    assert own.tolist() == [True, False]  # agent 0 follows agent 1 into cell 5; agent 1 must leave it in time


def test_dropped_scripts_free_their_agents_and_change_the_version():
    s = Scripts(3)
    s.add([0, 1, 2], np.array([[1, 2, 3], [4, 5, 6]]))
    version = s.version
    s.drop(np.array([1]))
    assert list(s) == [0, 2] and 1 not in s and s.version > version
    assert s.peek()[1].tolist() == [1, 3] and sorted(s.remaining_cells().tolist()) == [1, 3, 4, 6]
    s.drop(np.array([7]))  # no script: nothing changes
    assert list(s) == [0, 2]
