"""The scope of a prompt, over real HTTP: one prompt per deadlock neighbourhood (only its agents,
asked in parallel, merged in neighbourhood order, a bad reply falling back for its neighbourhood
only), and the paper's fleet scope sending the one prompt it always sent."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from llm_server import FakeServer, Reply, check_valid, fast_settings, rules_oracle
from llmdr import RunConfig, run_episode
from llmdr.cli import app
from llmdr.detection import DetectionWindow, RuleDetector
from llmdr.generators import random_instance, random_map
from llmdr.llm import PAPER, build_detector, neighbourhoods, read_trace, render
from llmdr.llm.fake_server import window_from_prompt

IDS = [2, 5, 7, 9, 12, 13, 20, 31]
KNOT, PAIR, SINGLE = [2, 5, 7], [12, 13], [31]  # the three neighbourhoods of window()


def window() -> DetectionWindow:
    """Three separated deadlocks: agents 2 and 5 stuck side by side with arrived 7 next to them
    (goals far: leader), 12 and 13 stuck near their goals (radiation), 31 stuck alone (leader);
    9 moves freely and 20 is arrived, both far from every stuck agent."""
    def still(r: int, c: int) -> list[list[int]]:
        return [[r, c]] * 3

    pos = [still(0, 0), still(0, 1), still(1, 1), [[5, 0], [5, 1], [5, 2]], still(20, 20), still(20, 21),
           still(30, 30), still(10, 10)]
    goals = [[0, 9], [0, 10], [1, 1], [5, 6], [20, 23], [20, 24], [30, 30], [10, 19]]
    goal = np.array(goals)
    dist = np.array([[abs(r - g[0]) + abs(c - g[1]) for r, c in p] for p, g in zip(pos, goals)])
    return DetectionWindow(4, np.array(IDS), goal, np.array(pos), dist == 0, dist)


def prompt_ids(body: dict) -> list[int]:
    """The agent ids listed in a request's prompt."""
    user = next(m["content"] for m in body["messages"] if m["role"] == "user")
    return window_from_prompt(user).agent_ids.tolist()


def detect(srv: FakeServer, tmp_path, w: DetectionWindow | None = None, **settings):
    detector = build_detector(fast_settings(srv, tmp_path, cache=False, **settings))
    try:
        return detector.detect(w if w is not None else window())
    finally:
        detector.close()


RULES = RuleDetector().detect(window()).groups


def test_the_neighbourhoods_of_a_window():
    assert neighbourhoods(window()) == [KNOT, PAIR, SINGLE]
    assert [g.agent_ids for g in RULES] == [tuple(KNOT), tuple(PAIR), tuple(SINGLE)]
    assert neighbourhoods(window().subset([9, 20])) == []  # nobody stuck: no prompt


def test_suspects_close_at_some_step_share_one_neighbourhood():
    """31 walks from 4 cells away from 12 to 3 away: one knot, asked about together."""
    w = window()
    pos = w.positions.copy()
    pos[IDS.index(31)] = [[20, 16], [20, 17], [20, 16]]  # wandering (a revisit), off its goal
    near = DetectionWindow(w.start_step, w.agent_ids, w.goals, pos, w.arrived, w.goal_distance)
    assert neighbourhoods(near) == [KNOT, [12, 13, 31]]


def test_each_neighbourhood_prompt_lists_only_its_agents_and_the_groups_merge(tmp_path):
    with FakeServer() as srv:
        det = detect(srv, tmp_path)
        asked = sorted(prompt_ids(body) for body in srv.requests)
    assert asked == [KNOT, PAIR, SINGLE]  # three requests, each with its own agents only
    assert det.groups == RULES and det.decided_by == "llm"
    assert (det.info["llm_calls"], det.info["prompts"], det.info["fallbacks"], det.info["scope"]) == (3, 3, 0, "neighbourhood")
    record = read_trace(tmp_path / "trace.jsonl")[0]
    assert [n["agents"] for n in record["neighbourhoods"]] == [KNOT, PAIR, SINGLE]
    assert sorted(x["neighbourhood"] for x in record["exchanges"]) == [0, 1, 2]


def test_two_separated_deadlocks_are_two_requests_and_one_detection(tmp_path):
    w = window().subset(KNOT + SINGLE + [9, 20])
    with FakeServer() as srv:
        det = detect(srv, tmp_path, w)
        assert srv.count == 2
    assert [g.agent_ids for g in det.groups] == [tuple(KNOT), tuple(SINGLE)]
    assert det.groups == RuleDetector().detect(w).groups


def test_the_fleet_scope_sends_the_papers_one_prompt(tmp_path):
    with FakeServer() as srv:
        det = detect(srv, tmp_path, scope="fleet")
        assert srv.count == 1
        sent = srv.requests[0]["messages"]
    assert sent == render(PAPER, window(), json_mode=True)  # every agent, the paper's template, unchanged
    assert prompt_ids(srv.requests[0]) == IDS
    assert det.groups == RULES and (det.info["prompts"], det.info["scope"]) == (1, "fleet")


def test_a_window_without_suspects_makes_no_call(tmp_path):
    with FakeServer() as srv:
        det = detect(srv, tmp_path, w=window().subset([9, 20]))
        assert srv.count == 0
    assert (det.groups, det.decided_by, det.info["gated"], det.info["llm_calls"]) == ((), "scope:neighbourhood", 1, 0)


def answer_for_single(reply: str):
    """The rule engine's answers, except ``reply`` for the prompt about agent 31."""
    return lambda body: Reply.ok(reply) if prompt_ids(body) == SINGLE else rules_oracle(body)


@pytest.mark.parametrize("fallback", ["rules", "none"])
@pytest.mark.parametrize("reply", ["not json", '{"groups": [{"agent_id": [2], "solution": "leader"}]}'])
def test_a_bad_reply_falls_back_for_its_neighbourhood_only(reply, fallback, tmp_path):
    """Unparseable, or naming agent 2 of another neighbourhood: repaired once, then the
    fallback decides for agent 31's neighbourhood; the other two keep the model's answer."""
    with FakeServer(responder=answer_for_single(reply)) as srv:
        det = detect(srv, tmp_path, fallback=fallback)
        assert srv.count == 4  # two answers, one ask and one repair
    kept = RULES if fallback == "rules" else RULES[:2]
    assert det.groups == kept and det.decided_by == f"llm+fallback:{fallback}"
    assert (det.info["fallbacks"], det.info["repairs"], det.info["llm_calls"]) == (1, 1, 4)
    record = read_trace(tmp_path / "trace.jsonl")[0]
    assert [n["decided_by"] for n in record["neighbourhoods"]] == ["llm", "llm", f"fallback:{fallback}"]
    assert record["failure"] == record["neighbourhoods"][2]["failure"] is not None
    if "agent_id" in reply:
        assert "agent IDs [2] are not among the listed agents" in record["failure"]


def slowest_first(order: list[list[int]]):
    """The rule engine's answers, the first neighbourhood of ``order`` slowest, the last quickest."""
    def respond(body):
        delay = 0.1 * (len(order) - order.index(prompt_ids(body)))
        return Reply.slow(delay, rules_oracle(body).content or "")
    return respond


def test_the_result_does_not_depend_on_completion_order(tmp_path):
    seen = []
    for i, (order, in_flight) in enumerate([([KNOT, PAIR, SINGLE], 3), ([SINGLE, PAIR, KNOT], 3), ([KNOT, PAIR, SINGLE], 1)]):
        with FakeServer(responder=slowest_first(order)) as srv:
            det = detect(srv, tmp_path / str(i), max_in_flight=in_flight)
            assert srv.max_concurrent == in_flight  # in parallel (3 at once), or one after another
        record = read_trace(tmp_path / str(i) / "trace.jsonl")[0]
        counts = {k: v for k, v in det.info.items() if k != "latency_s"}
        parts = [n["agents"] for n in record["neighbourhoods"]]
        replies = [(x["neighbourhood"], x["reply"]) for x in record["exchanges"]]
        seen.append((det.groups, det.decided_by, counts, parts, replies))
    assert seen[0] == seen[1] == seen[2] and seen[0][3] == [KNOT, PAIR, SINGLE]


def test_at_most_max_in_flight_neighbourhoods_at_once(tmp_path):
    with FakeServer(responder=slowest_first([KNOT, PAIR, SINGLE])) as srv:
        det = detect(srv, tmp_path, max_in_flight=2)
        assert srv.max_concurrent == 2 and srv.count == 3
    assert det.groups == RULES


def test_an_episode_in_neighbourhood_scope_is_the_rule_engines_episode(tmp_path):
    """24 agents on a 16x16 map, windows with up to three neighbourhoods: answered as the rule
    engine would (the digest prompt carries the BFS distances), the episode is the rule engine's."""
    inst = random_instance(random_map(16, 16, 0.2, 0), 24, seed=0, max_steps=64)
    reference = run_episode(inst, RunConfig(method="llmdr"))
    with FakeServer() as srv:
        detector = build_detector(fast_settings(srv, tmp_path, prompt="digest", cache=False, max_in_flight=3))
        episode = run_episode(inst, RunConfig(method="llmdr", detector=detector.spec), detector=detector)
        asked = detector.summary()["windows"] - detector.summary()["gated"]
        detector.close()
    check_valid(inst, episode)
    stats = episode.result.extra["detector"]
    assert episode.trajectory.paths == reference.trajectory.paths and episode.result.success
    assert [e["groups"] for e in episode.trajectory.events] == [e["groups"] for e in reference.trajectory.events]
    assert stats["llm_calls"] == stats["prompts"] == srv.count > asked > 0  # several prompts in some window
    assert stats["fallbacks"] == 0 and stats["disagreements"] == 0
    assert "scope=neighbourhood" in episode.trajectory.config["detector"]


def test_run_records_the_scope(tmp_path):
    runner = CliRunner()
    with FakeServer() as srv:
        res = runner.invoke(app, ["run", "--detector", "llm", "--base-url", srv.url, "--model", "any", "--agents", "8",
                                  "--seed", "3", "--method", "llmdr", "--no-cache", "--llm-scope", "fleet",
                                  "--out", str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    assert "scope=fleet" in json.loads((tmp_path / "r.json").read_text())["config"]["detector"]
    res = runner.invoke(app, ["run", "--detector", "llm", "--llm-scope", "map", "--agents", "3", "--method", "llmdr"])
    assert res.exit_code == 2 and "scope must be one of" in res.output, res.output
