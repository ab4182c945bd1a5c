"""The OpenAI-SDK client against a real HTTP server on 127.0.0.1: retries, Retry-After, faults, limits."""

import socket
import threading
import time

import pytest

from llm_server import SECRET, FakeServer, Reply
from llmdr.llm import LLMConfigError, LLMError, LLMUnavailableError, OpenAIClient, RetryPolicy, SamplingParams
from llmdr.llm.retry import Backoff, retry_after_seconds

MESSAGES = [{"role": "user", "content": "hello"}]
FAST = RetryPolicy(max_retries=2, base_delay=0.01, max_delay=0.05)


def client(server: FakeServer, **kw) -> OpenAIClient:
    return OpenAIClient("test-model", server.url, timeout=kw.pop("timeout", 0.5), retry=kw.pop("retry", FAST), **kw)


def test_a_valid_reply_with_usage_and_the_sampling_parameters():
    with FakeServer([Reply.ok('[{"agent_id": [1], "solution": "leader"}]')]) as srv:
        reply = client(srv).complete(MESSAGES, SamplingParams(temperature=0.0, seed=3, max_tokens=77))
    assert reply.text == '[{"agent_id": [1], "solution": "leader"}]'
    assert reply.prompt_tokens >= 1 and reply.completion_tokens >= 1 and reply.retries == 0 and not reply.cached
    body = srv.requests[0]
    assert (body["model"], body["temperature"], body["seed"], body["max_tokens"]) == ("test-model", 0.0, 3, 77)
    assert body["response_format"] == {"type": "json_object"} and reply.json_mode


def test_429_honours_retry_after():
    with FakeServer([Reply.error(429, retry_after="1"), Reply.ok("[]")]) as srv:
        t0 = time.perf_counter()
        reply = client(srv).complete(MESSAGES, SamplingParams())
        waited = time.perf_counter() - t0
    assert reply.text == "[]" and reply.retries == 1 and srv.count == 2
    assert waited >= 0.95  # the server asked for one second; the backoff alone is 10 ms


@pytest.mark.parametrize("fault", [Reply.error(500), Reply.error(503), Reply.dropped()], ids=["500", "503", "dropped"])
def test_transient_faults_are_retried(fault):
    with FakeServer([fault, Reply.ok("[]")]) as srv:
        reply = client(srv, timeout=0.3).complete(MESSAGES, SamplingParams())
    assert reply.text == "[]" and reply.retries == 1 and srv.count == 2


def test_a_timeout_is_not_retried_it_opens_the_breaker():
    """Another attempt would cost a whole timeout again: the breaker opens at once."""
    with FakeServer([Reply.slow(2.0), Reply.ok("[]")]) as srv:
        c = client(srv, timeout=0.3)
        with pytest.raises(LLMUnavailableError, match="timed out; gave up after 1 attempts") as info:
            c.complete(MESSAGES, SamplingParams())
    assert info.value.fault == "timeout" and c.breaker.state == "open" and srv.count == 1


def test_persistent_faults_end_in_a_clear_error():
    with FakeServer([Reply.error(500)] * 3) as srv:
        with pytest.raises(LLMUnavailableError) as info:
            client(srv).complete(MESSAGES, SamplingParams())
    assert "HTTP 500" in str(info.value) and "after 3 attempts" in str(info.value)
    assert info.value.retries == 2 and srv.count == 3


def test_unreachable_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed once the block ends: nothing listens there
    c = OpenAIClient("m", f"http://127.0.0.1:{port}/v1", timeout=0.5, retry=RetryPolicy(max_retries=1, base_delay=0.01))
    with pytest.raises(LLMUnavailableError, match="connection failed"):
        c.complete(MESSAGES, SamplingParams())


def test_missing_key_for_openai(monkeypatch):
    monkeypatch.delenv("LLMDR_TEST_KEY", raising=False)
    with pytest.raises(LLMConfigError, match="LLMDR_TEST_KEY is not set"):
        OpenAIClient("gpt-4o", api_key_env="LLMDR_TEST_KEY")


def test_local_endpoint_needs_no_key(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with FakeServer() as srv:
        OpenAIClient("m", srv.url).complete(MESSAGES, SamplingParams())
    assert srv.count == 1 and srv.auth_headers == ["Bearer no-key-needed"]


def test_a_named_key_variable_must_be_set(monkeypatch):
    monkeypatch.delenv("LLMDR_TEST_KEY", raising=False)
    with pytest.raises(LLMConfigError, match="LLMDR_TEST_KEY is not set"):
        OpenAIClient("m", "http://127.0.0.1:9/v1", api_key_env="LLMDR_TEST_KEY")


def test_rejected_key_is_not_retried_and_not_shown(monkeypatch):
    monkeypatch.setenv("LLMDR_TEST_KEY", SECRET)
    with FakeServer([Reply.error(401)]) as srv:
        with pytest.raises(LLMConfigError) as info:
            client(srv, api_key_env="LLMDR_TEST_KEY").complete(MESSAGES, SamplingParams())
    assert "401" in str(info.value) and SECRET not in str(info.value)
    assert srv.count == 1 and srv.auth_headers == [f"Bearer {SECRET}"]


def test_server_without_json_mode():
    with FakeServer(reject_json_mode=True) as srv:
        c = client(srv)
        reply = c.complete(MESSAGES, SamplingParams(json_mode=True))
        c.complete(MESSAGES, SamplingParams(json_mode=True))
    assert reply.text == "[]" and not reply.json_mode and c.json_supported is False
    assert ["response_format" in r for r in srv.requests] == [True, False, False]


def test_limit_on_requests_in_flight():
    with FakeServer(responder=lambda body: Reply.slow(0.15)) as srv:
        c = client(srv, max_in_flight=2)
        threads = [threading.Thread(target=c.complete, args=(MESSAGES, SamplingParams())) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert srv.count == 6 and srv.max_concurrent == 2


def test_other_http_errors_are_llm_errors():
    with FakeServer([Reply.error(418)]) as srv:
        with pytest.raises(LLMError, match="HTTP 418"):
            client(srv).complete(MESSAGES, SamplingParams(json_mode=False))


def test_retry_after_forms():
    assert retry_after_seconds({"Retry-After": "2"}) == 2.0
    assert retry_after_seconds({"retry-after-ms": "250"}) == 0.25
    assert retry_after_seconds({"Retry-After": "Wed, 21 Oct 2015 07:28:10 GMT"}, now=1445412480.0) == 10.0
    assert retry_after_seconds({"Retry-After": "soon"}) is None and retry_after_seconds({}) is None


def test_backoff_is_exponential_capped_and_jittered():
    b = Backoff(RetryPolicy(base_delay=1.0, max_delay=5.0, jitter=0.5, max_retry_after=3.0), seed=0)
    for attempt, full in enumerate([1.0, 2.0, 4.0, 5.0, 5.0]):
        assert full * 0.5 <= b.delay(attempt) <= full
    assert b.delay(0, retry_after=2.0) == 2.0 and b.delay(0, retry_after=60.0) == 3.0
