"""The LLM detector in whole episodes against the localhost endpoint: every fault case ends in
the documented behaviour and a valid solution; cache, gate, traces, shared use."""

import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from llm_server import FakeServer, RecordingRules, Reply, check_valid, fast_settings, pocket_corridor, run_llm, swap_3x3
from llmdr import RunConfig, run_episode
from llmdr.llm import build_detector, read_trace

GOOD = '[{"agent_id": [1], "solution": "leader"}]'  # the rule engine's answer to swap_3x3's first window
BROKEN = '[{"agent_id": [1], "solution": "leader"'

CASES = {
    # name: (script for the first window, decided_by of that window, counters of the episode)
    "valid": ([Reply.ok(GOOD)], "llm", {"fallbacks": 0, "repairs": 0, "retries": 0}),
    "fenced": ([Reply.ok(f"```json\n{GOOD}\n```")], "llm", {"fallbacks": 0, "repairs": 0}),
    "prose": ([Reply.ok(f"Agent 1 is stuck. Answer: {GOOD} That is all.")], "llm", {"fallbacks": 0, "repairs": 0}),
    "malformed-then-repaired": ([Reply.ok(BROKEN), Reply.ok(GOOD)], "llm", {"fallbacks": 0, "repairs": 1}),
    "malformed": ([Reply.ok(BROKEN), Reply.ok("no idea")], "fallback:rules", {"fallbacks": 1, "repairs": 1}),
    "unknown-ids": ([Reply.ok('[{"agent_id": [7], "solution": "leader"}]')] * 2, "fallback:rules", {"fallbacks": 1}),
    "duplicates": ([Reply.ok('[{"agent_id": [1, 1], "solution": "leader"}]')] * 2, "fallback:rules", {"fallbacks": 1}),
    "429-then-ok": ([Reply.error(429, retry_after="0"), Reply.ok(GOOD)], "llm", {"fallbacks": 0, "retries": 1}),
    "500-then-ok": ([Reply.error(500), Reply.ok(GOOD)], "llm", {"fallbacks": 0, "retries": 1}),
    "timeout": ([Reply.slow(1.5, GOOD)], "fallback:rules", {"fallbacks": 1, "retries": 0, "breaker_open": 0}),
    "dropped-then-ok": ([Reply.dropped(), Reply.ok(GOOD)], "llm", {"fallbacks": 0, "retries": 1}),
    "always-500": ([Reply.error(500)] * 3, "fallback:rules", {"fallbacks": 1, "retries": 2}),
    "not-a-completion-then-ok": ([Reply.garbage(), Reply.garbage()], "llm", {"fallbacks": 0, "repairs": 0, "retries": 2}),
    "not-a-completion": ([Reply.garbage()] * 3, "fallback:rules", {"fallbacks": 1, "repairs": 0, "retries": 2}),
    "null-content": ([Reply(None)] * 2, "fallback:rules", {"fallbacks": 1, "repairs": 1, "retries": 0}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_fault_cases(name, tmp_path):
    script, decided_by, counts = CASES[name]
    inst = swap_3x3()
    reference = run_episode(inst, RunConfig(method="llmdr"))
    with FakeServer(script) as srv:  # no cool-down: the window after a failed one tries the endpoint again
        episode = run_llm(inst, fast_settings(srv, tmp_path, cache=False, breaker_cooldown=0.0))
    events = episode.trajectory.events
    assert events[0]["decided_by"] == decided_by
    assert events[0]["groups"] == [{"agent_id": [1], "solution": "leader"}]
    stats = episode.result.extra["detector"]
    for key, value in counts.items():
        assert stats[key] == value, key
    # every answer equals the rule engine's, so the episode is the rule engine's episode
    assert episode.result.success and episode.trajectory.paths == reference.trajectory.paths
    records = read_trace(tmp_path / "trace.jsonl")
    assert [r["decided_by"] for r in records] == [e["decided_by"] for e in events]
    assert (records[0]["failure"] is not None) == decided_by.startswith("fallback")


def test_empty_answer_means_no_deadlock(tmp_path):
    inst = swap_3x3()
    with FakeServer([Reply.ok("[]")]) as srv:
        episode = run_llm(inst, fast_settings(srv, tmp_path))
    first = read_trace(tmp_path / "trace.jsonl")[0]
    assert first["decided_by"] == "llm" and first["groups"] == [] and first["rules"] != []
    assert episode.result.extra["detector"]["disagreements"] == 1
    assert episode.result.success  # later windows are answered by the oracle


def test_fallback_none_reports_no_deadlock(tmp_path):
    inst = swap_3x3()
    with FakeServer([Reply.error(500)] * 3) as srv:
        episode = run_llm(inst, fast_settings(srv, tmp_path, fallback="none", cache=False, breaker_cooldown=0.0))
    first = read_trace(tmp_path / "trace.jsonl")[0]
    assert first["decided_by"] == "fallback:none" and first["groups"] == [] and "HTTP 500" in first["failure"]
    assert episode.result.extra["detector"]["fallbacks"] == 1


def test_second_identical_run_makes_no_request(tmp_path):
    inst = pocket_corridor()
    with FakeServer() as srv:
        first = run_llm(inst, fast_settings(srv, tmp_path))
        calls = srv.count
        second = run_llm(inst, fast_settings(srv, tmp_path))
        assert srv.count == calls == first.result.extra["detector"]["llm_calls"] > 0
    assert second.result.extra["detector"]["llm_calls"] == 0
    assert second.result.extra["detector"]["cache_hits"] == calls
    assert second.trajectory.paths == first.trajectory.paths
    assert (second.result.success, second.result.steps, second.result.deadlocks) == (
        first.result.success, first.result.steps, first.result.deadlocks)


def test_cache_key_includes_sampling_parameters(tmp_path):
    inst = swap_3x3()
    with FakeServer() as srv:
        run_llm(inst, fast_settings(srv, tmp_path))
        calls = srv.count
        run_llm(inst, fast_settings(srv, tmp_path, temperature=0.7))
        assert srv.count == 2 * calls


def test_gate_skips_quiet_windows_and_sends_fewer_agents(tmp_path):
    inst = pocket_corridor()
    with FakeServer() as srv:
        open_ = run_llm(inst, fast_settings(srv, tmp_path / "open", gate="none", scope="fleet"))
        gated = run_llm(inst, fast_settings(srv, tmp_path / "gated", gate="rules", scope="fleet"))
    a, b = open_.result.extra["detector"], gated.result.extra["detector"]
    assert b["gated"] >= 1 and b["llm_calls"] == a["llm_calls"] - b["gated"]
    assert b["prompt_tokens"] < a["prompt_tokens"]
    assert gated.trajectory.paths == open_.trajectory.paths
    decided = [r["decided_by"] for r in read_trace(tmp_path / "gated" / "trace.jsonl")]
    assert "gate:rules" in decided and "llm" in decided


def test_trace_records_everything(tmp_path):
    inst = swap_3x3()
    with FakeServer([Reply.ok(BROKEN)]) as srv:
        run_llm(inst, fast_settings(srv, tmp_path, prompt="digest"))
    rec = read_trace(tmp_path / "trace.jsonl")[0]
    for key in ("step", "model", "prompt_version", "candidates", "sent", "messages", "reply", "groups", "rules",
                "decided_by", "exchanges", "llm_calls", "prompt_tokens", "completion_tokens", "latency_s",
                "cache_hits", "retries", "repairs", "fallbacks"):
        assert key in rec, key
    assert rec["prompt_version"].startswith("digest@") and rec["messages"][0]["role"] == "system"
    assert [x["kind"] for x in rec["exchanges"]] == ["ask", "repair"]
    assert "no complete JSON" in rec["exchanges"][0]["error"] and rec["repairs"] == 1 and rec["llm_calls"] == 2


def test_prompt_version_is_in_the_result(tmp_path):
    with FakeServer() as srv:
        episode = run_llm(swap_3x3(), fast_settings(srv, tmp_path, prompt="digest"))
    spec = episode.trajectory.config["detector"]
    assert spec.startswith("llm:model=test-model,prompt=digest@")
    assert episode.trajectory.events[0]["info"]["prompt"].startswith("digest@")


def test_one_detector_shared_by_concurrent_episodes(tmp_path):
    with FakeServer() as srv:
        detector = build_detector(fast_settings(srv, tmp_path, cache=False, max_in_flight=2))
        instances = [swap_3x3(), pocket_corridor()] * 3
        with ThreadPoolExecutor(4) as pool:
            episodes = list(pool.map(lambda i: run_episode(i, RunConfig(method="llmdr"), detector=detector), instances))
        detector.close()
        assert srv.max_concurrent <= 2
    for inst, ep in zip(instances, episodes):
        check_valid(inst, ep)
        assert ep.result.success
    assert detector.summary()["llm_calls"] == srv.count == sum(ep.result.extra["detector"]["llm_calls"] for ep in episodes)


def test_same_groups_and_episode_as_the_rule_engine(tmp_path):
    """End to end: scripted with the rule engine's own answers, the LLM detector reproduces its episode."""
    for inst in (swap_3x3(), pocket_corridor()):
        rules = RecordingRules()
        reference = run_episode(inst, RunConfig(method="llmdr"), detector=rules)
        check_valid(inst, reference)
        assert reference.result.success and reference.result.deadlocks >= 1
        script = [Reply.ok(json.dumps([g.to_json() for g in det.groups])) for det in rules.answers]
        with FakeServer(script, responder=lambda body: Reply.error(500)) as srv:
            settings = fast_settings(srv, tmp_path / inst.name, json_mode=False, cache=False, scope="fleet")
            episode = run_llm(inst, settings)
            assert srv.count == len(script)
        assert [e["groups"] for e in episode.trajectory.events] == [e["groups"] for e in reference.trajectory.events]
        assert {e["decided_by"] for e in episode.trajectory.events} == {"llm"}
        assert episode.trajectory.paths == reference.trajectory.paths
        assert (episode.result.success, episode.result.steps) == (True, reference.result.steps)
