import numpy as np
import pytest

from llmdr import (
    Grid,
    InstanceError,
    MapFormatError,
    format_map,
    load_instance_set,
    make_instance,
    parse_map,
    random_instance,
    random_map,
    read_map,
    read_scen,
    warehouse_map,
    write_map,
)
from llmdr.distances import UNREACHABLE, distance_field
from llmdr.generators import connected_components

MAP = "type octile\nheight 2\nwidth 4\nmap\n.@T.\nGSOW\n"


def test_parse_map_blocked_and_free_characters():
    g = parse_map(MAP, source="x.map")
    assert g.shape == (2, 4)
    assert g.obstacles.tolist() == [[False, True, True, False], [False, False, True, True]]


def test_write_and_read_round_trip(tmp_path):
    g = random_map(7, 9, 0.3, seed=1)
    write_map(g, tmp_path / "r.map")
    assert read_map(tmp_path / "r.map") == g
    assert format_map(g).startswith("type octile\nheight 7\nwidth 9\nmap\n")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("type octile\nheight 1\nwidth 2\nmap\n.X\n", r"x\.map.*row 0, col 1: unknown map character 'X'"),
        ("type octile\nheight 2\nwidth 2\nmap\n..\n", r"x\.map: header says height 2 but the map has 1 rows"),
        ("type octile\nheight 1\nwidth 3\nmap\n..\n", r"x\.map, line 5: row has 2 cells, header says width 3"),
        ("type octile\nheight 1\nwidth 2\n..\n", r"x\.map, line 4: expected 'key value'"),
        ("type octile\nwidth 2\nmap\n..\n", r"x\.map: header needs integer 'height'"),
    ],
)
def test_bad_maps_name_file_and_line(text, message):
    with pytest.raises(MapFormatError, match=message):
        parse_map(text, source="x.map")


def test_missing_map_file_is_a_clear_error(tmp_path):
    with pytest.raises(MapFormatError, match="cannot read map file"):
        read_map(tmp_path / "nope.map")


def test_scen_x_is_col_y_is_row(tmp_path):
    grid = Grid.from_rows(["....", "...."])
    scen = tmp_path / "a.scen"
    scen.write_text("version 1\n0\tm.map\t4\t2\t3\t0\t0\t1\t3.0\n0\tm.map\t4\t2\t1\t1\t2\t0\t2.0\n")
    inst = read_scen(scen, grid, num_agents=1)
    assert inst.starts.tolist() == [[0, 3]] and inst.goals.tolist() == [[1, 0]]
    assert read_scen(scen, grid).num_agents == 2
    with pytest.raises(InstanceError, match="asked for 3 agents"):
        read_scen(scen, grid, num_agents=3)


def test_scen_for_another_map_size(tmp_path):
    scen = tmp_path / "b.scen"
    scen.write_text("version 1\n0\tm.map\t8\t8\t0\t0\t1\t1\t2.0\n")
    with pytest.raises(InstanceError, match=r"b\.scen, line 2: scenario is for a 8x8 map"):
        read_scen(scen, Grid.from_rows([".."]))


@pytest.mark.parametrize(
    ("starts", "goals", "message"),
    [
        ([[0, 1]], [[0, 0]], r"agent 0: start \[0, 1\] is on an obstacle"),
        ([[0, 0]], [[5, 0]], r"agent 0: goal \[5, 0\] is outside the 2x3 map"),
        ([[0, 0], [0, 0]], [[1, 0], [1, 1]], r"agents 0 and 1 share the start \[0, 0\]"),
        ([[0, 0], [1, 0]], [[1, 1], [1, 1]], r"agents 0 and 1 share the goal \[1, 1\]"),
        ([[0, 0]], [[0, 2]], r"agent 0: goal \[0, 2\] is unreachable from start \[0, 0\]"),
        ([[0, 0]], [[1, 0], [1, 1]], r"1 starts but 2 goals"),
    ],
)
def test_bad_instances_name_agent_and_cell(starts, goals, message):
    grid = Grid.from_rows([".@.", "..@"])
    with pytest.raises(InstanceError, match=message):
        make_instance(grid, starts, goals, name="t")


def test_distance_field_matches_a_plain_bfs():
    g = random_map(20, 25, 0.3, seed=4)
    free = [(int(r), int(c)) for r, c in zip(*np.nonzero(~g.obstacles))]
    goal = free[len(free) // 2]
    d = distance_field(g, goal)
    ref = np.full(g.shape, UNREACHABLE)
    ref[goal] = 0
    queue = [goal]
    for r, c in queue:
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (r + dr, c + dc)
            if g.is_free(n) and ref[n] == UNREACHABLE:
                ref[n] = ref[r, c] + 1
                queue.append(n)
    assert np.array_equal(d, ref)


def test_random_instance_distinct_and_reachable():
    g = random_map(30, 30, 0.3, seed=2)
    inst = random_instance(g, 40, seed=5)
    assert len({tuple(s) for s in inst.starts.tolist()}) == 40
    assert len({tuple(s) for s in inst.goals.tolist()}) == 40
    comp = connected_components(g)
    assert all(comp[tuple(s)] == comp[tuple(t)] for s, t in zip(inst.starts, inst.goals))
    assert random_instance(g, 40, seed=5).starts.tolist() == inst.starts.tolist()


def test_warehouse_generator_matches_the_shared_map(data_dir):
    shared = read_map(data_dir / "maps" / "warehouse-10-20-10-2-1.map")
    assert warehouse_map("warehouse-10-20-10-2-1") == shared


def test_warehouse_name_is_checked():
    with pytest.raises(ValueError, match="warehouse-10-20-10-2-1"):
        warehouse_map("warehouse-big")
    assert warehouse_map("warehouse-2-2-3-1-1").shape == (7, 2 + 2 * 1 + 6 + 1)


def test_shared_instance_sets_load(data_dir):
    s = load_instance_set("paper100/warehouse_8agents", data=data_dir)
    assert len(s) == 100 and s.num_agents == 8 and s.max_steps == 512
    r = load_instance_set("dhc40/random40_4agents", data=data_dir)
    assert r.instances[0].grid.shape == (40, 40)


def test_set_with_bad_instance_names_it(tmp_path):
    doc = '{"name": "t", "num_agents": 1, "max_steps": 9, "instances": [{"grid": [".@"], "starts": [[0, 1]], "goals": [[0, 0]]}]}'
    (tmp_path / "t.json").write_text(doc)
    with pytest.raises(InstanceError, match=r"t\.json instance 0: agent 0: start \[0, 1\] is on an obstacle"):
        load_instance_set(tmp_path / "t.json")
    (tmp_path / "u.json").write_text("{")
    with pytest.raises(InstanceError, match=r"u\.json, line 1: invalid JSON"):
        load_instance_set(tmp_path / "u.json")
