import pytest

from llmdr import (
    Grid,
    IllegalMoveError,
    RunConfig,
    SwapConflictError,
    VertexConflictError,
    WrongResultError,
    validate_paths,
    validate_trajectory,
)

GRID = Grid.from_rows(["...", ".@.", "..."])


def test_a_valid_solution_passes():
    paths = [[[0, 0], [0, 1], [0, 2]], [[2, 2], [2, 1], [2, 0]]]
    validate_paths(GRID, [[0, 0], [2, 2]], [[0, 2], [2, 0]], paths, success=True, steps=2)


def test_jump_is_illegal():
    with pytest.raises(IllegalMoveError, match="agent 0 jumps") as e:
        validate_paths(GRID, [[0, 0]], [[0, 2]], [[[0, 0], [0, 2]]])
    assert e.value.agents == (0,) and e.value.step == 1


def test_obstacle_and_off_map_are_illegal():
    with pytest.raises(IllegalMoveError, match="obstacle"):
        validate_paths(GRID, [[0, 1]], [[1, 1]], [[[0, 1], [1, 1]]])
    with pytest.raises(IllegalMoveError, match="off the map"):
        validate_paths(GRID, [[0, 0]], [[0, 0]], [[[0, 0], [-1, 0]]])


def test_wrong_start_is_illegal():
    with pytest.raises(IllegalMoveError, match="not at its start"):
        validate_paths(GRID, [[0, 0]], [[0, 1]], [[[0, 1], [0, 1]]])


def test_vertex_conflict_names_agents_step_and_cell():
    paths = [[[0, 0], [0, 1]], [[0, 2], [0, 1]]]
    with pytest.raises(VertexConflictError) as e:
        validate_paths(GRID, [[0, 0], [0, 2]], [[0, 1], [0, 0]], paths)
    assert e.value.agents == (0, 1) and e.value.step == 1 and e.value.cell == (0, 1)


def test_swap_conflict():
    paths = [[[0, 0], [0, 1]], [[0, 1], [0, 0]]]
    with pytest.raises(SwapConflictError) as e:
        validate_paths(GRID, [[0, 0], [0, 1]], [[0, 1], [0, 0]], paths)
    assert set(e.value.agents) == {0, 1} and e.value.step == 1


def test_rotation_is_not_a_swap():
    grid = Grid.from_rows(["..", ".."])
    paths = [[[0, 0], [0, 1]], [[0, 1], [1, 1]], [[1, 1], [1, 0]], [[1, 0], [0, 0]]]
    validate_paths(grid, [[0, 0], [0, 1], [1, 1], [1, 0]], [[0, 1], [1, 1], [1, 0], [0, 0]], paths, True, 1)


def test_wrong_reported_result():
    paths = [[[0, 0], [0, 1], [0, 2]]]
    with pytest.raises(WrongResultError, match="steps"):
        validate_paths(GRID, [[0, 0]], [[0, 2]], paths, success=True, steps=5)
    with pytest.raises(WrongResultError, match="reported failure"):
        validate_paths(GRID, [[0, 0]], [[0, 2]], paths, success=False)
    with pytest.raises(WrongResultError, match="reported success"):
        validate_paths(GRID, [[0, 0]], [[1, 0]], paths, success=True)
    # success must be the *first* step at which all agents are on their goals
    late = [[[0, 0], [0, 1], [0, 2], [0, 2]]]
    with pytest.raises(WrongResultError, match="first at step 2"):
        validate_paths(GRID, [[0, 0]], [[0, 2]], late, success=True)


def test_trajectory_document_is_checked():
    paths = [[[0, 0], [0, 1], [0, 2]]]
    result = {"instance": "t", "num_agents": 1, "success": True, "steps": 2, "sum_of_costs": 2, "makespan": 2,
              "lower_bound": 2, "isr": 1.0, "detection_loops": 0, "deadlocks": 0, "deadlocked_agents": 0,
              "involvements": 0, "wall_time": 0.0, "extra": {}}
    doc = {"format": "llmdr-trajectory/1", "instance": "t", "grid": GRID.to_rows(), "starts": [[0, 0]],
           "goals": [[0, 2]], "paths": paths, "success": True, "steps": 2, "max_steps": 8, "config": RunConfig().to_dict(),
           "result": result, "events": []}
    validate_trajectory(doc)
    doc["paths"] = [[[0, 0], [1, 1], [0, 2]]]
    with pytest.raises(IllegalMoveError, match=r"^paths: agent 0 is on an obstacle at step 1"):
        validate_trajectory(doc)
