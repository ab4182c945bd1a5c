"""Generated instance sets in bench configs (``generate:``), the shipped ``scale`` config, and
a slice of it run for real on Ray (``--ray local``)."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from llmdr.bench import BenchConfigError, config_from_dict, config_from_flags, load_bench_config, make_plan, run_bench
from llmdr.bench.config import GeneratedSet, parse_generated
from llmdr.bench.tasks import generated_set, run_task, write_generated_set
from llmdr.errors import MapFormatError
from llmdr.grid import read_map
from llmdr.instance import load_instance_set

SMALL = "generate:map=random-12-12-0.2,agents=4,instances=3,seed=5,max_steps=40"


@pytest.fixture(autouse=True)
def _cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LLMDR_CACHE", str(tmp_path / "cache"))


def test_a_generate_mapping_is_one_canonical_set_per_team_size() -> None:
    doc = {"sets": [{"generate": "warehouse-10-20-10-2-1", "agents": [8, 16], "max_steps": 99},
                    "generate: map=random-12-12-0.2, agents=4", "paper100/warehouse_64agents"],
           "methods": ["base"]}
    assert config_from_dict(doc).sets == (
        "generate:map=warehouse-10-20-10-2-1,agents=8,instances=10,seed=0,max_steps=99",
        "generate:map=warehouse-10-20-10-2-1,agents=16,instances=10,seed=0,max_steps=99",
        "generate:map=random-12-12-0.2,agents=4,instances=10,seed=0",
        "paper100/warehouse_64agents",
    )
    assert parse_generated(SMALL) == GeneratedSet("random-12-12-0.2", 4, 3, 5, 40)
    assert parse_generated(SMALL).spec == SMALL


@pytest.mark.parametrize(("entry", "message"), [
    ({"generate": "random-12-12-0.2", "agents": [4], "size": 3}, "sets[0]: unknown key(s) ['size']"),
    ({"generate": "random-12-12-0.2"}, "sets[0]: missing agents"),
    ({"agents": [4]}, "sets[0]: missing generate"),
    ({"generate": "random-12-12-0.2", "agents": [4, 4]}, "sets[0].agents lists 4 more than once"),
    ({"generate": "random-12-12-0.2", "agents": [4], "instances": 0}, "instances must be an integer >= 1, got 0"),
    ({"generate": "random-12-12-0.2", "agents": [4], "seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"generate": "random-12-12-1.5", "agents": [4]}, "random map names look like random-256-256-0.2"),
    ({"generate": "../etc/x", "agents": [4]}, "map must be a map name"),
    ("generate:map=random-12-12-0.2,agent=4", "unknown key(s) ['agent']; known: ['agents', 'instances', 'map'"),
])
def test_a_bad_generated_set_names_the_entry_and_the_value(entry: object, message: str) -> None:
    with pytest.raises(BenchConfigError) as err:
        config_from_dict({"sets": [entry], "methods": ["base"]})
    assert message in str(err.value)


def test_a_generated_set_on_the_command_line_is_checked() -> None:
    with pytest.raises(BenchConfigError, match="agents must be an integer >= 1, got 0"):
        config_from_flags(["generate:map=random-12-12-0.2,agents=0"], "base")


def test_generated_instances_are_seeded_and_a_prefix_of_the_full_set() -> None:
    gs = parse_generated(SMALL)
    full, first = generated_set(gs, 3), generated_set(gs, 1)
    assert [i.name for i in full.instances] == ["random-12-12-0.2_4agents#0", "random-12-12-0.2_4agents#1",
                                                 "random-12-12-0.2_4agents#2"]
    assert np.array_equal(first.instances[0].starts, full.instances[0].starts)
    assert first.instances[0].grid == full.instances[0].grid
    assert full.instances[0].grid != full.instances[1].grid  # a fresh random map per instance
    assert {i.max_steps for i in full.instances} == {40} and full.num_agents == 4


def test_the_generated_warehouse_is_the_data_directory_map() -> None:
    data = os.environ.get("LLMDR_DATA")
    if not data or not (Path(data) / "maps" / "warehouse-10-20-10-2-1.map").is_file():
        pytest.skip("no shared data directory with maps/warehouse-10-20-10-2-1.map")
    gs = GeneratedSet("warehouse-10-20-10-2-1", 8, 1)
    named = GeneratedSet("warehouse", 8, 1)  # not a generator name: read from the data directory
    with pytest.raises(MapFormatError, match="maps/warehouse.map: cannot read map file"):
        generated_set(named, 1, data)

    assert generated_set(gs, 1).instances[0].grid == read_map(Path(data) / "maps" / "warehouse-10-20-10-2-1.map")


def test_the_cache_file_is_an_ordinary_set_file_written_once(tmp_path: Path) -> None:
    gs = parse_generated(SMALL)
    path = write_generated_set(gs, 2)
    assert path.parent == tmp_path / "cache" / "sets" and path.name.endswith("-2.json")
    loaded = load_instance_set(path)  # validates every instance
    drawn = generated_set(gs, 2)
    for a, b in zip(loaded.instances, drawn.instances, strict=True):
        assert a.grid == b.grid and np.array_equal(a.goals, b.goals) and a.max_steps == b.max_steps == 40
    assert json.loads(path.read_text())["generated"] == SMALL
    stamp = path.stat().st_mtime_ns
    assert write_generated_set(gs, 2) == path and path.stat().st_mtime_ns == stamp


def test_the_plan_names_a_generated_set_by_its_spec_and_a_worker_without_the_file_draws_it() -> None:
    cfg = config_from_flags([SMALL], "base,pibt", policy="greedy", limit=2)
    plan = make_plan(cfg)
    (ref,) = plan.sets
    assert (ref.id, ref.generate, ref.map, ref.agents, ref.size, ref.max_steps) == (
        SMALL, SMALL, "random-12-12-0.2", 4, 2, 40)
    assert len(plan.tasks) == 4 and all(t.columns[0].key.startswith(SMALL + "|") for t in plan.tasks)
    assert plan.run_config.sets == (SMALL,)
    rows_from_file = run_task(plan.tasks[1])
    Path(ref.path).unlink()
    moved = replace(plan.tasks[1], set=replace(ref, path=ref.path + ".elsewhere"))
    rows_drawn = run_task(moved)
    pick = lambda rows: [(r["success"], r["steps"], r["sum_of_costs"], r["error"]) for r in rows]  # noqa: E731
    assert pick(rows_from_file) == pick(rows_drawn) and rows_drawn[0]["error"] is None
    assert 0 < rows_drawn[0]["loop_time"] <= rows_drawn[0]["wall_time"]  # the step loop, without the set-up


def test_scale_is_shipped_with_its_six_sizes_and_four_methods() -> None:
    cfg = load_bench_config("scale")
    sizes = [(g.map, g.agents, g.instances) for g in map(parse_generated, cfg.sets)]
    assert sizes == [("warehouse-10-20-10-2-1", n, 10) for n in (128, 256, 512)] + [
        ("random-256-256-0.2", n, 10) for n in (256, 512, 1024)]
    assert [m.label for m in cfg.methods] == ["base", "base+llmdr(rules)", "pibt", "lacam(time=30)"]


def test_a_slice_of_scale_runs_on_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'llmdr[ray]'); the Ray backend is untested")
    cfg = load_bench_config("scale")
    smallest = replace(parse_generated(cfg.sets[0]), instances=1, max_steps=32)
    sliced = replace(cfg, sets=(smallest.spec,))
    out = tmp_path / "scale.jsonl"
    run = run_bench(sliced, out, workers=1, ray_address="local")
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    header, episodes = rows[0], [r for r in rows if r["kind"] == "episode"]
    assert run.written == 4 and run.errors == 0 and header["ray"] == "local"
    assert [s["id"] for s in header["sets"]] == [smallest.spec]
    assert sorted(r["method"] for r in episodes) == sorted(m.label for m in cfg.methods)
    assert all(r["set"] == smallest.spec and r["agents"] == 128 and 1 <= r["steps"] <= 32 for r in episodes)
    assert {r["pid"] for r in episodes} != {os.getpid()}
