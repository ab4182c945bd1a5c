"""benchmarks/resolver_profile.py: the parts of LLMDR's step add up to the loop, and nothing stays wrapped."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import resolver_profile  # noqa: E402

from llmdr import strategies  # noqa: E402


def test_the_parts_of_an_episode_add_up_to_its_step_loop_and_the_originals_come_back():
    original = strategies.StrategizedPibt.step
    total, steps, timers = resolver_profile.profile("warehouse", 24, 1)
    assert strategies.StrategizedPibt.step is original
    assert steps > 0 and timers.calls["policy"] > 0 and timers.calls["resolver step"] > 0
    assert 0 < sum(timers.seconds.values()) <= total
    assert all(seconds >= 0 for seconds in timers.seconds.values())  # self times: inner parts taken out
    text = resolver_profile.report(total, steps, timers)
    assert "unattributed" in text and "resolver step" in text


def test_a_part_timed_inside_another_is_taken_out_of_it():
    timers = resolver_profile.Timers()
    inner = timers.wrap("inner", lambda: sum(range(20000)))
    outer = timers.wrap("outer", lambda: inner() + inner())
    outer()
    assert timers.calls == {"inner": 2, "outer": 1}
    assert timers.seconds["outer"] < timers.seconds["inner"]  # the outer one's own work is one addition
