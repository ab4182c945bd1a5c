"""benchmarks/resolver_speed.py: the figures of one size come from validated episodes, moves and network rows counted."""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import resolver_speed  # noqa: E402

from llmdr import make_policy, random_instance, warehouse_map  # noqa: E402


def test_one_size_reports_ratios_moves_and_network_rows_of_both_methods():
    row = resolver_speed.measure("warehouse", 16, 1, "learned")
    assert row["llmdr_sr"] == 100.0
    assert 0 < row["llmdr_moves"] <= 16 and 0 < row["base_moves"] <= 16
    assert row["base_rows"] > 0 and row["llmdr_rows"] > 0
    assert row["ratio"] == row["llmdr_ms"] / row["base_ms"]
    assert abs(row["episode_ratio"] - row["ratio"] * row["llmdr_el"] / row["base_el"]) < 1e-9
    assert resolver_speed.rows_text(row) == f"{row['base_rows']:.0f}/{row['llmdr_rows']:.0f}"


def test_an_episode_counts_its_own_moves_and_rows_only():
    policy = make_policy("learned")
    counter = resolver_speed.count_rows(policy)
    assert counter is not None
    inst = random_instance(warehouse_map(), 8, seed=3)
    first = resolver_speed.timed_episode(inst, "base", policy, 0)
    again = resolver_speed.timed_episode(inst, "base", policy, 0)
    assert first.rows == again.rows > 0 and counter.rows == 2 * first.rows  # the memo is the episode's
    assert first.moves == again.moves and 0 < first.moves <= 8 * first.steps
    assert resolver_speed.count_rows(make_policy("greedy")) is None


def test_the_step_limit_sweep_times_the_base_at_each_scaled_limit():
    row = resolver_speed.measure("warehouse", 8, 1, "learned", [0.25, 1.0])
    limit = random_instance(warehouse_map(), 8, seed=1000).max_steps
    out = row["limits"]
    assert [e["limit"] for e in out] == [round(0.25 * limit), limit]
    assert all(e["base_ms"] > 0 and e["ratio"] == row["llmdr_ms"] / e["base_ms"] for e in out)
    assert out[1]["base_ms"] == row["base_ms"] and out[1]["base_sr"] == row["base_sr"]  # x1: the base timed above
    assert "limits" not in resolver_speed.measure("warehouse", 4, 1, "learned")
    assert resolver_speed.parse_factors("0.5, 2") == [0.5, 2.0]
    for bad in ("0,1", "x", ""):
        try:
            resolver_speed.parse_factors(bad)
        except SystemExit as exc:
            assert "--limits" in str(exc)
        else:
            raise AssertionError(f"{bad!r} was accepted")


class _StepEnv:
    def __init__(self) -> None:
        self.step_count = 0


class _Still:
    """A policy whose every call takes measurable time."""

    name = "still"

    def action_probs(self, env):
        time.sleep(0.001)


def test_calls_asked_of_states_later_rolled_back_are_told_apart():
    counting = resolver_speed.CountingPolicy(_Still())  # type: ignore[arg-type]
    env = _StepEnv()
    for step in (0, 1, 2, 3):  # a look-ahead from step 0
        env.step_count = step
        counting.action_probs(env)
    env.step_count = 1  # rolled back to step 0: the call at 0 is used, those at 1..3 were of states never executed
    counting.action_probs(env)
    assert counting.calls == 5
    assert 0 < counting.rolled_back < counting.seconds
    kept = counting.seconds - counting.rolled_back
    env.step_count = 2  # onward in time: nothing more rolled back
    counting.action_probs(env)
    assert counting.seconds - counting.rolled_back > kept
    assert len(counting._asked) == 3  # steps 0, 1, 2


def test_the_rolled_back_share_and_network_ratio_come_from_the_episodes():
    row = resolver_speed.measure("warehouse", 12, 1, "learned")
    assert 0.0 <= row["rolled_back_share"] < 1.0
    assert 0 < row["floor_kept"] <= row["floor"]
    assert row["net_ratio"] is not None and row["net_ratio"] > 0
    assert resolver_speed.ratio_text(None) == "-" and resolver_speed.ratio_text(1.234) == "1.23"
