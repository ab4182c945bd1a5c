"""Prompt templates: Prompt 1 in full, the digest's facts, versions, repair."""

import numpy as np

from llmdr.detection import DetectionWindow
from llmdr.llm import DIGEST, PAPER, get_prompt, render
from llmdr.llm.facts import window_facts
from llmdr.llm.fake_server import window_from_prompt
from llmdr.llm.prompts import repair_messages


def window() -> DetectionWindow:
    """Agent 0 wanders, agent 1 does not move, agent 4 sits on its goal next to agent 1."""
    pos = np.array([
        [[0, 0], [0, 1], [0, 0], [0, 1], [0, 0]],
        [[0, 2]] * 5,
        [[1, 2]] * 5,
    ])
    return DetectionWindow(
        8, np.array([0, 1, 4]), np.array([[0, 2], [0, 0], [1, 2]]), pos,
        np.array([[False] * 5, [False] * 5, [True] * 5]), np.array([[2, 1, 2, 1, 2], [2] * 5, [0] * 5]),
    )


def test_paper_prompt_has_the_three_steps_rules_window_and_format():
    system, user = render(PAPER, window(), json_mode=False)
    assert system["role"] == "system" and "manager" in system["content"] and "deadlock" in system["content"]
    text = user["content"]
    for part in ("You are given 4 action logs", "1. Classify deadlocks", "No movement", "Wandering",
                 'Always "Arrived"', "Arrived and stationary", "Consistent movement", "2. Group deadlocked agents",
                 "2-Manhattan distance", "3. Provide solutions", '"leader"', "more than 8", '"radiation"',
                 "No agent may appear in more than one group", "No trivial groups", "No deadlock: []",
                 '[{"agent_id": [Agent IDs in the same group], "solution": "leader" or "radiation"}]'):
        assert part in text, part
    assert ("Agent 1, Goal: [0, 0], Step 0 (Position: [0, 2], Not arrived), Step 1 (Position: [0, 2], Not arrived)"
            in text)
    assert "Agent 4, Goal: [1, 2], Step 0 (Position: [1, 2], Arrived)" in text


def test_json_mode_asks_for_an_object():
    text = render(PAPER, window(), json_mode=True)[1]["content"]
    assert '{"groups": [{"agent_id"' in text and "No deadlock: {\"groups\": []}" in text


def test_digest_states_the_facts():
    text = render(DIGEST, window(), json_mode=False)[1]["content"]
    line0 = next(line for line in text.splitlines() if line.startswith("Agent 0:"))
    assert "cells [0, 0] -> [0, 1] -> [0, 0] -> [0, 1] -> [0, 0]" in line0
    assert "moves 4 of 4" in line0 and "revisited a cell: yes" in line0
    assert "distance to goal by step: 2, 1, 2, 1, 2 (no progress 2 -> 2)" in line0
    assert "near: 1 (not arrived)" in line0
    line1 = next(line for line in text.splitlines() if line.startswith("Agent 1:"))
    assert "moves 0 of 4" in line1 and "near: 0 (not arrived), 4 (arrived)" in line1
    assert "(at goal)" in next(line for line in text.splitlines() if line.startswith("Agent 4:"))


def test_facts():
    f0, f1, f4 = window_facts(window())
    assert (f0.moves, f0.revisited, f0.progressed, f0.distinct_cells, f0.goal_gap) == (4, True, False, 2, 2)
    assert (f1.moves, f1.revisited, f1.near) == (0, False, ((0, False), (4, True)))
    assert f4.arrived[-1] and f4.goal_gap == 0


def test_versions_are_stable_and_distinct():
    assert PAPER.version == f"paper@{PAPER.hash}" and len(PAPER.hash) == 8
    assert PAPER.hash != DIGEST.hash
    assert get_prompt("digest") is DIGEST


def test_both_prompts_carry_the_whole_window():
    w = window()
    for prompt in (PAPER, DIGEST):
        back = window_from_prompt(render(prompt, w, json_mode=True)[1]["content"])
        assert back is not None
        assert back.agent_ids.tolist() == w.agent_ids.tolist()
        assert np.array_equal(back.positions, w.positions) and np.array_equal(back.goals, w.goals)
        assert np.array_equal(back.arrived[:, -1], w.arrived[:, -1])


def test_repair_states_the_error_after_the_reply():
    msgs = render(PAPER, window(), json_mode=False)
    out = repair_messages(msgs, "oops", "agent IDs [9] are not among the listed agents")
    assert out[:2] == msgs and out[2] == {"role": "assistant", "content": "oops"}
    assert out[3]["role"] == "user" and "[9] are not among" in out[3]["content"]
