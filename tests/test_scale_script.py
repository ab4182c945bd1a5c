"""benchmarks/scale.py: the per-step target is judged on the step loop's time when the rows have it."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import scale  # noqa: E402

from llmdr import RunConfig, random_instance, run_episode, warehouse_map  # noqa: E402


def _row(method: str, wall: float, loop: float | None, steps: int) -> dict:
    return {"set": "s", "map": "m", "agents": 8, "method": method, "wall_time": wall, "loop_time": loop,
            "steps": steps, "success": True, "lower_bound": 5, "peak_rss_mb": 100.0, "error": None}


def test_the_loop_columns_and_the_target_come_from_the_rows_loop_time():
    entries = scale.summarise([_row("base", 1.0, 0.5, 100), _row("base+llmdr(rules)", 1.0, 0.6, 50)])
    base, llmdr = entries
    assert base["ms_per_step"] == 10.0 and base["loop_ms_per_step"] == 5.0
    assert llmdr["x_base"] == 2.0 and abs(llmdr["loop_x_base"] - 2.4) < 1e-12
    line = scale.targets(entries)
    assert "2.40x base per executed step in the step loop (target <= 1.5x: not met; whole episodes 2.00x)" in line
    assert "| 5.00 | 1.00 |" in scale.table(entries)


def test_rows_without_a_loop_time_are_judged_on_whole_episodes():
    entries = scale.summarise([_row("base", 1.0, None, 100), _row("base+llmdr(rules)", 0.6, None, 50)])
    assert entries[1]["loop_x_base"] is None
    assert "1.20x base per executed step whole episodes (target <= 1.5x: met)" in scale.targets(entries)


def test_an_episode_records_its_step_loop_time_within_its_wall_time():
    ep = run_episode(random_instance(warehouse_map(), 6, seed=2), RunConfig(policy="greedy"))
    assert 0 < ep.result.extra["loop_time"] <= ep.result.wall_time
