"""The LLM path under faults, over real HTTP: a hostile localhost server with one mode per fault.

Each case asserts the documented outcome: malformed replies are retried like a 500 and then
fall back, never ending an episode; the circuit breaker makes a dead endpoint cost one
short burst of attempts; ``llmdr run`` and the bench's preflight stop (or fall back) before
the first episode; the key is written nowhere, even when the server echoes it; the cache
never ends a run and never loses a reply; ``--trace`` is checked up front.
"""

import json
import logging
import os
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llm_server import SECRET, FakeServer, Reply, check_valid, fast_settings, pocket_corridor, run_llm, swap_3x3
from llmdr import RunConfig, run_episode
from llmdr.bench.config import config_from_dict
from llmdr.bench.preflight import resolve_detectors
from llmdr.cli import app
from llmdr.llm import LLMConfigError, LLMError, LLMUnavailableError, OpenAIClient, RetryPolicy, SamplingParams
from llmdr.llm.breaker import CircuitBreaker
from llmdr.llm.cache import CACHE_FILE, CachedClient, ReplyCache
from llmdr.llm.errors import CircuitOpenError
from llmdr.llm.fake_server import FAULTS, fault_responder
from llmdr.llm.openai_client import is_openai_api, resolve_api_key
from llmdr.llm.settings import build_detector
from llmdr.llm.trace import read_trace
from llmdr.llm.types import Completion

runner = CliRunner()
MESSAGES = [{"role": "user", "content": "hello"}]
FAST = RetryPolicy(max_retries=4, base_delay=0.01, max_delay=0.05)
SMALL = ["--agents", "8", "--seed", "3", "--method", "llmdr"]
# a 200 that is not a chat completion, or a reply that never arrives whole: a transport fault
MALFORMED = ["not-json", "html", "empty", "truncated", "no-choices", "drop", "cut"]
ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def client(server: FakeServer, **kw) -> OpenAIClient:
    return OpenAIClient("test-model", server.url, timeout=kw.pop("timeout", 0.5), retry=kw.pop("retry", FAST), **kw)


def always(mode: str) -> FakeServer:
    return FakeServer(responder=fault_responder(mode))


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- malformed replies are transport faults -----------------------------------------------------
@pytest.mark.parametrize("mode", MALFORMED + ["500"])
def test_a_malformed_reply_is_retried_like_a_500(mode):
    with FakeServer([FAULTS[mode], Reply.ok("[]")]) as srv:
        reply = client(srv).complete(MESSAGES, SamplingParams())
    assert (reply.text, reply.retries, srv.count) == ("[]", 1, 2)


@pytest.mark.parametrize("mode", MALFORMED + ["500"])
def test_an_always_failing_endpoint_falls_back_for_the_whole_episode(mode, tmp_path):
    """A whole episode against a server that only misbehaves: a valid episode (the rule
    engine's), every window decided by the fallback, and only ``threshold`` requests made."""
    inst = pocket_corridor()
    reference = run_episode(inst, RunConfig(method="llmdr"))
    with always(mode) as srv:
        t0 = time.perf_counter()
        episode = run_llm(inst, fast_settings(srv, tmp_path, cache=False, max_retries=4, scope="fleet"))
        elapsed = time.perf_counter() - t0
    stats = episode.result.extra["detector"]
    assert episode.trajectory.paths == reference.trajectory.paths and episode.result.success
    assert {e["decided_by"] for e in episode.trajectory.events} == {"fallback:rules"}
    assert srv.count == 3 and stats["retries"] == 2  # the breaker opened after 3 failed attempts
    records = read_trace(tmp_path / "trace.jsonl")
    assert stats["fallbacks"] == len(records) >= 2 and stats["breaker_open"] == stats["fallbacks"] - 1
    assert "gave up after 3 attempts (circuit open" in records[0]["failure"] and elapsed < 5


def test_null_content_is_a_reply_that_fails_to_parse(tmp_path):
    """``"content": null`` is an (empty) answer, not a transport fault: repaired once, then the fallback."""
    with always("null-content") as srv:
        episode = run_llm(swap_3x3(), fast_settings(srv, tmp_path, cache=False))
    stats = episode.result.extra["detector"]
    assert stats["retries"] == 0 and stats["breaker_open"] == 0
    assert stats["repairs"] == stats["fallbacks"] >= 1 and srv.count == 2 * stats["fallbacks"]
    assert "reply: ''" in read_trace(tmp_path / "trace.jsonl")[0]["failure"]


def test_always_429_opens_the_breaker_after_honouring_retry_after():
    with FakeServer(responder=lambda body: Reply.error(429, retry_after="0.2")) as srv:
        c = client(srv)
        t0 = time.perf_counter()
        with pytest.raises(LLMUnavailableError, match="HTTP 429; gave up after 3 attempts"):
            c.complete(MESSAGES, SamplingParams())
        assert 0.4 <= time.perf_counter() - t0 < 2 and srv.count == 3
        with pytest.raises(CircuitOpenError):
            c.complete(MESSAGES, SamplingParams())
        assert srv.count == 3


def test_a_hanging_endpoint_costs_one_timeout(tmp_path):
    inst = pocket_corridor()
    with FakeServer(responder=lambda body: Reply.slow(3.0)) as srv:
        t0 = time.perf_counter()
        episode = run_llm(inst, fast_settings(srv, tmp_path, cache=False, timeout=0.3))
        elapsed = time.perf_counter() - t0
        assert srv.count == 1
    check_valid(inst, episode)
    assert episode.result.success and elapsed < 2.0
    assert episode.result.extra["detector"]["breaker_open"] == episode.result.extra["detector"]["fallbacks"] - 1


# -- the circuit breaker ------------------------------------------------------------------------
class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_breaker_opens_cools_down_and_half_opens():
    clock = Clock()
    b = CircuitBreaker(threshold=3, cooldown=10.0, max_cooldown=25.0, clock=clock)
    assert [b.failure(), b.failure()] == [False, False] and b.allow()
    assert b.failure() and b.state == "open" and not b.allow() and b.remaining() == 10.0
    clock.now += 10.0
    assert b.allow() and b.state == "half-open" and not b.allow()  # one trial at a time
    assert b.failure() and b.cooldown == 20.0 and not b.allow()  # a failed trial doubles the cool-down
    clock.now += 20.0
    assert b.allow() and b.failure() and b.cooldown == 25.0 and b.opened == 3  # capped
    clock.now += 25.0
    assert b.allow()
    b.success()
    assert b.state == "closed" and b.cooldown == 10.0 and b.allow()
    assert not b.failure() and b.failure(trip=True)  # a timeout opens it at once


def test_breaker_through_the_client():
    script = [Reply.error(500)] * 3 + [Reply.ok("[]")]
    with FakeServer(script) as srv:
        c = client(srv, breaker=CircuitBreaker(threshold=3, cooldown=0.3))
        with pytest.raises(LLMUnavailableError, match="circuit open for"):
            c.complete(MESSAGES, SamplingParams())
        with pytest.raises(CircuitOpenError, match="skipped, circuit open after 3 consecutive failures"):
            c.complete(MESSAGES, SamplingParams())
        assert srv.count == 3  # no request while it is open
        time.sleep(0.35)
        assert c.complete(MESSAGES, SamplingParams()).text == "[]" and c.breaker.state == "closed"
        assert srv.count == 4


def test_a_4xx_answer_closes_the_count():
    """A server that answers (even 418) is up: failures must be consecutive to open the breaker."""
    script = [Reply.error(500), Reply.error(500), Reply.error(418), Reply.error(500), Reply.error(500), Reply.ok("[]")]
    with FakeServer(script) as srv:
        c = client(srv, retry=RetryPolicy(max_retries=2, base_delay=0.01))
        with pytest.raises(LLMError, match="HTTP 418") as info:
            c.complete(MESSAGES, SamplingParams(json_mode=False))
        assert not isinstance(info.value, LLMUnavailableError)
        assert c.complete(MESSAGES, SamplingParams(json_mode=False)).text == "[]" and c.breaker.opened == 0


# -- preflight: llmdr run and llmdr bench ---------------------------------------------------------
def test_run_stops_before_the_first_episode_when_the_endpoint_answers_500(tmp_path):
    out = tmp_path / "run.json"
    with always("500") as srv:
        res = runner.invoke(app, ["run", "--detector", "llm:base_delay=0.01", "--base-url", srv.url, "--model", "x",
                                  *SMALL, "--out", str(out), "--no-cache"])
        assert srv.count == 3  # the probe's attempts, no episode
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert lines[0].startswith(f"error: {srv.url} does not answer (HTTP 500, 3 attempts)")
    assert "--no-llm-preflight" in lines[0] and not out.exists()


@pytest.mark.parametrize("case", ["closed", "hang", "not-json"])
def test_run_stops_with_one_line(case, tmp_path):
    if case == "closed":
        url, srv = f"http://127.0.0.1:{closed_port()}/v1", None
    else:
        srv = (FakeServer(responder=lambda body: Reply.slow(3.0)) if case == "hang" else always(case)).start()
        url = srv.url
    t0 = time.perf_counter()
    res = runner.invoke(app, ["run", "--detector", "llm:base_delay=0.01", "--base-url", url, "--model", "x",
                              "--llm-timeout", "0.3", *SMALL, "--no-cache"])
    elapsed = time.perf_counter() - t0
    if srv is not None:
        srv.stop()
    expected = {"closed": f"error: no server at {url} (connection failed", "hang": f"error: {url} does not answer "
                "(request timed out, 1 attempt)", "not-json": f"error: {url} does not answer (malformed reply: not JSON"}
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert res.output.startswith(expected[case]) and elapsed < 2.5


def test_without_preflight_the_run_falls_back(tmp_path):
    out = tmp_path / "run.json"
    with always("500") as srv:
        res = runner.invoke(app, ["run", "--detector", "llm:base_delay=0.01,preflight=false,scope=fleet", "--base-url", srv.url,
                                  "--model", "x", *SMALL, "--out", str(out), "--no-cache"])
        assert srv.count == 3
    assert res.exit_code == 0, res.output
    extra = json.loads(out.read_text())["result"]["extra"]["detector"]
    assert extra["llm_calls"] == 0 and extra["breaker_open"] == extra["fallbacks"] - 1 >= 1
    assert f"{int(extra['fallbacks'])} fallbacks ({int(extra['breaker_open'])} with the circuit open)" in res.output


def test_a_rejected_key_stops_the_run_before_the_first_episode(monkeypatch):
    monkeypatch.setenv("LLMDR_SECRET_KEY", SECRET)
    with FakeServer(responder=lambda body: Reply.error(401)) as srv:
        res = runner.invoke(app, ["run", "--detector", "llm", "--base-url", srv.url, "--model", "x",
                                  "--api-key-env", "LLMDR_SECRET_KEY", *SMALL, "--no-cache"])
        assert srv.count == 1
    assert res.exit_code == 2 and "HTTP 401, the API key was rejected" in res.output and SECRET not in res.output


def bench_config(url: str, fallback: list[str], extra: str = "") -> object:
    return config_from_dict({"sets": ["x"], "methods": [
        {"spec": f"base+llmdr(llm: model=m, base_url={url}, base_delay=0.01{extra})", "label": "llm", "fallback": fallback},
    ]})


def test_bench_preflight_asks_the_endpoint(tmp_path, monkeypatch):
    """A socket that accepts connections is not enough: a 500-only server is skipped, with the reason."""
    monkeypatch.setenv("LLMDR_CACHE", str(tmp_path))
    with always("500") as srv:
        resolved, choices = resolve_detectors(bench_config(srv.url, ["rules"]))
        assert resolved.methods[0].detector == "rules" and "does not answer (HTTP 500, 3 attempts)" in choices["llm"].note
        with pytest.raises(ValueError, match="no usable detector: .*does not answer"):
            resolve_detectors(bench_config(srv.url, []))
        asked = srv.count
        resolved, _ = resolve_detectors(bench_config(srv.url, [], ", preflight=false"))
        assert srv.count == asked and "preflight=false" in resolved.methods[0].detector  # run anyway, not asked
    with FakeServer() as srv:
        resolved, choices = resolve_detectors(bench_config(srv.url, ["rules"]))
        assert srv.count == 1 and choices["llm"].note == "" and resolved.methods[0].detector.startswith("llm:")


# -- secrets ---------------------------------------------------------------------------------------
def test_the_openai_key_goes_only_to_the_openai_api(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    assert resolve_api_key(None) == SECRET and resolve_api_key("https://api.openai.com/v1") == SECRET
    for url in ("http://127.0.0.1:8000/v1", "https://api.openai.com.example.net/v1",
                "https://example.net/v1?host=api.openai.com", "http://api.openai.com/v1"):
        assert not is_openai_api(url) and resolve_api_key(url) == "no-key-needed", url
    assert resolve_api_key("http://127.0.0.1:8000/v1", "OPENAI_API_KEY") == SECRET  # named: sent
    with FakeServer() as srv:
        client(srv).complete(MESSAGES, SamplingParams())
    assert srv.auth_headers == ["Bearer no-key-needed"]


def test_a_named_but_unset_key_is_a_config_error(monkeypatch):
    monkeypatch.delenv("LLMDR_UNSET_KEY", raising=False)
    with pytest.raises(LLMConfigError, match="LLMDR_UNSET_KEY is not set"):
        resolve_api_key("http://127.0.0.1:8000/v1", "LLMDR_UNSET_KEY")


def test_an_echoed_key_is_written_nowhere(tmp_path, monkeypatch):
    """The server echoes the Authorization header in replies and error bodies; the key reaches
    no output, trace, cache, result or ``llm check`` report."""
    monkeypatch.setenv("LLMDR_SECRET_KEY", SECRET)
    echo, echo_error = FAULTS["echo-auth"], FAULTS["echo-auth-error"]
    script = [echo, echo, echo, echo_error, echo_error]  # probe, ask + repair, an error (JSON mode, then without)
    with FakeServer(script, responder=lambda body: echo) as srv:
        res = runner.invoke(app, ["run", "--detector", "llm", "--base-url", srv.url, "--model", "any",
                                  "--api-key-env", "LLMDR_SECRET_KEY", *SMALL, "--llm-scope", "fleet", "--cache-dir", str(tmp_path / "cache"),
                                  "--trace", str(tmp_path / "trace.jsonl"), "--out", str(tmp_path / "run.json")])
        check = runner.invoke(app, ["llm", "check", "--base-url", srv.url, "--model", "any",
                                    "--api-key-env", "LLMDR_SECRET_KEY"])
        assert set(srv.auth_headers) == {f"Bearer {SECRET}"}
    assert res.exit_code == 0 and check.exit_code == 0, res.output + check.output
    trace = (tmp_path / "trace.jsonl").read_text()
    assert "you sent:  Bearer ***" in trace and "scripted HTTP 400 Bearer ***" in trace
    assert "Bearer ***" in check.output
    db = sqlite3.connect(tmp_path / "cache" / CACHE_FILE)
    cached = json.dumps(db.execute("SELECT * FROM replies").fetchall())
    db.close()
    assert "Bearer ***" in cached
    files = [p.read_bytes().decode("utf-8", "replace") for p in tmp_path.rglob("*") if p.is_file()]
    for text in [res.output, check.output, cached, *files]:
        assert SECRET not in text


def test_an_echoed_key_in_an_error_message_is_masked(monkeypatch):
    monkeypatch.setenv("LLMDR_SECRET_KEY", SECRET)
    with FakeServer([FAULTS["echo-auth-error"]]) as srv:
        with pytest.raises(Exception) as info:
            client(srv, api_key_env="LLMDR_SECRET_KEY").complete(MESSAGES, SamplingParams(json_mode=False))
    assert "HTTP 400" in str(info.value) and "Bearer ***" in str(info.value) and SECRET not in str(info.value)


# -- the cache -------------------------------------------------------------------------------------
class Counting:
    """An inner client that counts its calls."""

    model = "m"

    def __init__(self, endpoint: str = "http://a/v1") -> None:
        self.endpoint = endpoint
        self.calls = 0

    def complete(self, messages, params) -> Completion:
        self.calls += 1
        return Completion(f"reply {self.calls}", "m", 3, 4, 0.1)

    def close(self) -> None:
        pass


def ask(inner: Counting, cache_dir: Path, times: int = 2) -> list[str]:
    cached = CachedClient(inner, ReplyCache(cache_dir))
    texts = [cached.complete(MESSAGES, SamplingParams()).text for _ in range(times)]
    cached.close()
    return texts


def test_the_cache_key_includes_the_base_url(tmp_path):
    a, b = Counting("http://a/v1"), Counting("http://b/v1")
    assert ask(a, tmp_path) == ["reply 1", "reply 1"] and ask(b, tmp_path) == ["reply 1", "reply 1"]
    assert (a.calls, b.calls) == (1, 1)


def _corrupt(path: Path) -> None:
    path.write_bytes(b"this is not a sqlite file at all" * 64)


def _truncated(path: Path) -> None:
    ask(Counting(), path.parent, 1)
    db = sqlite3.connect(path)
    db.execute("PRAGMA journal_mode = DELETE")
    db.executemany("INSERT INTO replies VALUES (?, 'm', ?, 1, 1, 0.1, 0, 0)", [(str(i), "x" * 500) for i in range(200)])
    db.commit()
    db.close()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


def _wrong_schema(path: Path) -> None:
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE replies (key TEXT PRIMARY KEY, reply TEXT)")
    db.commit()
    db.close()


def _a_directory(path: Path) -> None:
    path.mkdir()


@pytest.mark.parametrize("damage", [_corrupt, _truncated, _wrong_schema, _a_directory],
                         ids=["corrupt", "truncated", "wrong-schema", "unreadable-directory"])
def test_a_bad_cache_warns_once_and_runs_uncached(damage, tmp_path, caplog):
    damage(tmp_path / CACHE_FILE)
    inner = Counting()
    with caplog.at_level(logging.WARNING, logger="llmdr.llm.cache"):
        assert ask(inner, tmp_path, 3) == ["reply 1", "reply 2", "reply 3"]
    assert inner.calls == 3
    warnings = [r.getMessage() for r in caplog.records if r.name == "llmdr.llm.cache"]
    assert len(warnings) == 1 and "continuing without the cache" in warnings[0], warnings


@pytest.mark.skipif(ROOT, reason="root reads and writes any file: permissions cannot be tested")
@pytest.mark.parametrize("mode", [0o000, 0o444], ids=["unreadable", "read-only"])
def test_an_unreadable_or_read_only_cache_warns_once(mode, tmp_path, caplog):
    ask(Counting(), tmp_path, 1)
    for p in tmp_path.iterdir():
        p.chmod(mode)
    tmp_path.chmod(0o555)
    inner = Counting("http://other/v1")  # a miss: the reply must be stored, which cannot work
    try:
        with caplog.at_level(logging.WARNING, logger="llmdr.llm.cache"):
            texts = ask(inner, tmp_path, 2)
    finally:
        tmp_path.chmod(0o755)
    assert texts == ["reply 1", "reply 2"] and inner.calls == 2
    assert len([r for r in caplog.records if r.name == "llmdr.llm.cache"]) == 1


def test_a_reply_is_kept_when_storing_it_fails(tmp_path, caplog):
    """A paid-for reply is returned although the write fails (reads still work: a trigger refuses inserts)."""
    inner = Counting()
    cached = CachedClient(inner, ReplyCache(tmp_path))
    other = sqlite3.connect(tmp_path / CACHE_FILE)
    other.execute("CREATE TRIGGER full BEFORE INSERT ON replies BEGIN SELECT RAISE(ABORT, 'disk full'); END")
    other.commit()
    other.close()
    with caplog.at_level(logging.WARNING, logger="llmdr.llm.cache"):
        first = cached.complete(MESSAGES, SamplingParams())
        second = cached.complete(MESSAGES, SamplingParams())
    cached.close()
    assert (first.text, second.text, inner.calls) == ("reply 1", "reply 2", 2) and not cached.cache.usable
    assert len([r for r in caplog.records if r.name == "llmdr.llm.cache"]) == 1


WRITER = """
import sys
from llmdr.llm.cache import ReplyCache
from llmdr.llm.types import Completion
cache = ReplyCache(sys.argv[1])
for i in range(150):
    assert cache.put(f"{sys.argv[2]}-{i}", Completion("x" * 200, "m")), cache.problem
cache.close()
"""


def test_two_processes_write_one_cache(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path), name], stderr=subprocess.PIPE, text=True)
             for name in ("a", "b")]
    errors = [p.communicate(timeout=60)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    assert errors == ["", ""]
    cache = ReplyCache(tmp_path)
    assert len(cache) == 300 and cache.usable
    cache.close()


def test_run_with_a_corrupt_cache_prints_one_warning(tmp_path):
    _corrupt(tmp_path / CACHE_FILE)
    with FakeServer() as srv:
        res = runner.invoke(app, ["run", "--detector", "llm", "--base-url", srv.url, "--model", "x", *SMALL,
                                  "--cache-dir", str(tmp_path)])
    assert res.exit_code == 0, res.output
    warnings = [line for line in res.output.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "reply cache" in warnings[0] and "continuing without the cache" in warnings[0]


# -- --trace is checked before the first episode -------------------------------------------------
@pytest.mark.parametrize("where", ["directory", "under-a-file"])
def test_a_bad_trace_path_stops_the_run_up_front(where, tmp_path):
    (tmp_path / "file.txt").write_text("x")
    trace = tmp_path if where == "directory" else tmp_path / "file.txt" / "trace.jsonl"
    with FakeServer() as srv:
        res = runner.invoke(app, ["run", "--detector", "llm", "--base-url", srv.url, "--model", "x", *SMALL,
                                  "--no-cache", "--trace", str(trace)])
        assert srv.count == 0
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert res.output.startswith(f"error: --trace {trace}")


def test_build_detector_keeps_the_preflight_setting(tmp_path):
    with FakeServer() as srv:
        detector = build_detector(fast_settings(srv, tmp_path, preflight=False))
        detector.check()
        assert srv.count == 0
        detector.preflight = True
        detector.check()
        assert srv.count == 1
        detector.close()


def test_a_transient_lock_while_opening_the_cache_is_tried_again(tmp_path, monkeypatch):
    # SQLite answers the WAL switch with "database is locked" at once (no busy wait) while another process
    # opens the same file: the cache tries again instead of turning itself off.
    import llmdr.llm.cache as cache_module

    real_open, calls = cache_module._open, []

    def flaky_open(path):
        calls.append(path)
        if len(calls) == 1:
            raise sqlite3.OperationalError("database is locked")
        return real_open(path)

    monkeypatch.setattr(cache_module, "_open", flaky_open)
    cache = ReplyCache(tmp_path)
    assert cache.usable and len(calls) == 2
    assert cache.put("k", Completion("x", "m")) and cache.get("k").text == "x"
    cache.close()


def test_a_lasting_lock_or_a_broken_file_still_turns_the_cache_off(tmp_path, monkeypatch):
    import llmdr.llm.cache as cache_module

    def locked(path):
        raise sqlite3.OperationalError("database is locked")

    monkeypatch.setattr(cache_module, "_open", locked)
    monkeypatch.setattr(cache_module, "BUSY_TIMEOUT_S", 0.2)
    started = time.monotonic()
    with pytest.raises(sqlite3.OperationalError):
        cache_module._connect(tmp_path / "c.sqlite")
    assert time.monotonic() - started < 2.0  # it gave up at the deadline
    assert not ReplyCache(tmp_path).usable
    monkeypatch.undo()
    (tmp_path / "other").mkdir()
    _corrupt(tmp_path / "other" / CACHE_FILE)  # not a lock: given up at once
    assert not ReplyCache(tmp_path / "other").usable
