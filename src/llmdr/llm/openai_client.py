"""``OpenAIClient``: any OpenAI-compatible chat endpoint through the official ``openai`` SDK.

OpenAI itself, vLLM, Ollama, llama.cpp's server, LM Studio: pass ``base_url``. The SDK's own
retries are off; this module retries 429, 5xx, timeouts, dropped connections and malformed
replies (a 200 whose body is not a chat completion: HTML, empty, truncated, no choices) with
exponential backoff and jitter, honouring ``Retry-After``, and counts every retry. A
:class:`~llmdr.llm.breaker.CircuitBreaker` stops the calls after consecutive failures. The
reply body is read and checked here, not by the SDK, so a bad body is a typed fault.

The key: ``$OPENAI_API_KEY`` is sent only to ``https://api.openai.com``; any other endpoint
gets a key only from a variable named explicitly (``api_key_env``). Every text a client
returns (reply, model name, error) has the key masked, even when a server echoes it. The SDK
is imported when a client is made, never when llmdr is imported.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlparse

from llmdr.llm.breaker import CircuitBreaker
from llmdr.llm.errors import CircuitOpenError, LLMConfigError, LLMError, LLMUnavailableError
from llmdr.llm.redact import redact
from llmdr.llm.retry import RETRY_STATUSES, Backoff, RetryPolicy, retry_after_seconds
from llmdr.llm.types import Completion, Message, SamplingParams

DEFAULT_KEY_ENV = "OPENAI_API_KEY"
OPENAI_HOST = "api.openai.com"
LOCAL_PLACEHOLDER_KEY = "no-key-needed"  # local servers ignore the key, the SDK insists on one
CONNECT_TIMEOUT = 10.0  # seconds to open a connection (capped by the request timeout)


def import_openai() -> Any:
    """The ``openai`` module, or :class:`LLMConfigError` saying how to install it."""
    try:
        import openai
    except ImportError:
        raise LLMConfigError("the LLM detector needs the openai SDK: pip install 'llmdr[llm]'") from None
    return openai


def is_openai_api(base_url: str | None) -> bool:
    """Whether ``base_url`` is OpenAI's own API (``None``, or ``https://api.openai.com/...``)."""
    if base_url is None:
        return True
    parsed = urlparse(base_url)
    return parsed.scheme == "https" and (parsed.hostname or "").lower() == OPENAI_HOST


def resolve_api_key(base_url: str | None, key_env: str | None = None) -> str:
    """The key to send to ``base_url``.

    Args:
        base_url: the endpoint (``None`` = OpenAI).
        key_env: the variable named explicitly (``--api-key-env``), or ``None``.

    Returns:
        ``$key_env`` when named; else ``$OPENAI_API_KEY`` for OpenAI's API; else a placeholder
        (another endpoint never receives ``$OPENAI_API_KEY`` unless it is named).

    Raises:
        LLMConfigError: the named variable, or ``OPENAI_API_KEY`` for OpenAI, is not set.
    """
    name = key_env or (DEFAULT_KEY_ENV if is_openai_api(base_url) else None)
    if name is None:
        return LOCAL_PLACEHOLDER_KEY
    key = os.environ.get(name, "").strip()
    if key:
        return key
    hint = "Export it" if key_env else "Export it, name another variable with --api-key-env,"
    raise LLMConfigError(
        f"no API key: the environment variable {name} is not set. {hint} or point --base-url at a local server"
    )


@dataclass(frozen=True)
class _Body:
    """What a chat completion body says."""

    text: str
    model: str
    prompt_tokens: int
    completion_tokens: int


class OpenAIClient:
    """An :class:`~llmdr.llm.types.LLMClient` on the ``openai`` SDK; safe to share between threads.

    Args:
        model: the model name the endpoint knows, e.g. ``gpt-4o`` or ``qwen2.5-7b-instruct``.
        base_url: the endpoint (``None`` = OpenAI), e.g. ``http://localhost:8000/v1``.
        api_key_env: the variable that holds the key (``None``: see :func:`resolve_api_key`).
        timeout: seconds per request.
        retry: when and how long to retry.
        max_in_flight: the most requests this client has open at once.
        breaker: the endpoint's circuit breaker (default: 3 failures, 30 s).
    """

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        api_key_env: str | None = None,
        timeout: float = 60.0,
        retry: RetryPolicy | None = None,
        max_in_flight: int = 4,
        breaker: CircuitBreaker | None = None,
    ) -> None:
        if max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.model = model
        self.base_url = base_url
        self.endpoint = base_url or f"https://{OPENAI_HOST}/v1"
        self.retry = retry or RetryPolicy()
        self.breaker = breaker or CircuitBreaker()
        key = resolve_api_key(base_url, api_key_env)
        self.secrets: tuple[str, ...] = (key,) if key != LOCAL_PLACEHOLDER_KEY else ()
        self._openai = import_openai()
        limits = self._openai.Timeout(timeout, connect=min(timeout, CONNECT_TIMEOUT))
        self._sdk = self._openai.OpenAI(api_key=key, base_url=base_url, timeout=limits, max_retries=0)
        self._slots = threading.BoundedSemaphore(max_in_flight)
        self._backoff = Backoff(self.retry)
        self.json_supported: bool | None = None  # unknown until the server accepts or refuses it

    def complete(self, messages: Sequence[Message], params: SamplingParams) -> Completion:
        """One reply, retrying transient faults; raises :class:`LLMError` subclasses otherwise.

        Raises:
            CircuitOpenError: the breaker is open; no request was made.
            LLMUnavailableError: every attempt failed, or the breaker opened meanwhile.
        """
        retries = 0
        while True:
            if not self.breaker.allow():
                self._refuse(retries)
            try:
                reply = self._attempt(messages, params, retries)
            except _Transient as fault:
                opened = self.breaker.failure(trip=fault.trip)
                if opened or retries >= self.retry.max_retries:
                    why = f" (circuit open for {self.breaker.remaining():.0f} s)" if opened else ""
                    message = f"{self.endpoint}: {fault.reason}; gave up after {retries + 1} attempts{why}"
                    raise LLMUnavailableError(self._clean(message), retries, fault.kind, self._clean(fault.reason)) from None
                time.sleep(self._backoff.delay(retries, fault.retry_after))
                retries += 1
                continue
            except LLMError:
                self.breaker.success()  # the server answered (a 4xx): it is up
                raise
            self.breaker.success()
            return reply

    def _refuse(self, retries: int) -> None:
        """Raise for a request the open breaker holds back."""
        message = (
            f"{self.endpoint}: skipped, circuit open after {self.breaker.threshold} consecutive failures "
            f"(next try in {self.breaker.remaining():.0f} s)"
        )
        if retries:
            raise LLMUnavailableError(message, retries, "circuit", "circuit open")
        raise CircuitOpenError(message, 0, "circuit", "circuit open")

    def _attempt(self, messages: Sequence[Message], params: SamplingParams, retries: int) -> Completion:
        use_json = params.json_mode and self.json_supported is not False
        t0 = time.perf_counter()
        try:
            with self._slots:
                raw = self._sdk.chat.completions.with_raw_response.create(**self._request(messages, params, use_json))
                text = raw.text
        except self._openai.APIStatusError as exc:
            if use_json and self.json_supported is None and exc.status_code in (400, 422):
                self.json_supported = False  # the server refuses response_format: ask again without it
                return self._attempt(messages, params, retries)
            raise self._status_error(exc, retries) from None
        except self._openai.APITimeoutError:
            raise _Transient("request timed out", kind="timeout", trip=True) from None
        except self._openai.APIConnectionError as exc:
            raise _Transient(f"connection failed ({self._cause(exc)})", kind="connect") from None
        except self._openai.OpenAIError as exc:  # any other unreadable response
            raise _Transient(f"unusable response ({type(exc).__name__})") from None
        body = parse_body(self._clean(text), self.model)  # masked first: a message may show part of the body
        if use_json:
            self.json_supported = True
        return Completion(
            text=self._clean(body.text), model=self._clean(body.model), prompt_tokens=body.prompt_tokens,
            completion_tokens=body.completion_tokens, latency_s=time.perf_counter() - t0, retries=retries,
            json_mode=use_json,
        )

    def _request(self, messages: Sequence[Message], params: SamplingParams, use_json: bool) -> dict[str, Any]:
        req: dict[str, Any] = {
            "model": self.model,
            "messages": [dict(m) for m in messages],
            "temperature": params.temperature,
            "max_tokens": params.max_tokens,
        }
        if params.seed is not None:
            req["seed"] = params.seed
        if use_json:
            req["response_format"] = {"type": "json_object"}
        return req

    def _status_error(self, exc: Any, retries: int) -> Exception:
        """Map an HTTP error to a transient fault (retried) or a clear, key-free :class:`LLMError`."""
        status = int(exc.status_code)
        detail = " ".join(self._clean(str(getattr(exc, "message", "") or "")).split())[:200]
        if status == 429 and getattr(exc, "code", None) == "insufficient_quota":
            return LLMConfigError(f"{self.endpoint}: HTTP 429 insufficient quota: {detail}", retries)
        if status in RETRY_STATUSES or status >= 500:
            headers: Mapping[str, str] = dict(exc.response.headers) if getattr(exc, "response", None) is not None else {}
            return _Transient(f"HTTP {status}", retry_after_seconds(headers), kind="http")
        if status in (401, 403):
            return LLMConfigError(f"{self.endpoint}: HTTP {status}, the API key was rejected; check the key variable", retries)
        if status == 404:
            return LLMConfigError(f"{self.endpoint}: HTTP 404, no model {self.model!r} or no chat endpoint there", retries)
        return LLMError(f"{self.endpoint}: HTTP {status}: {detail}", retries)

    def _cause(self, exc: BaseException) -> str:
        cause = exc.__cause__ or exc.__context__
        return type(cause).__name__ if cause is not None else "no response"

    def _clean(self, text: str) -> str:
        """``text`` with the key masked."""
        return redact(text, self.secrets)

    def list_models(self) -> list[str]:
        """Model names the endpoint lists (``GET /models``); empty when it has no such route."""
        try:
            return sorted(self._clean(str(m.id)) for m in self._sdk.models.list())
        except (self._openai.OpenAIError, ValueError, TypeError, AttributeError):
            return []

    def close(self) -> None:
        """Close the HTTP connection pool."""
        self._sdk.close()


def parse_body(text: str, model: str) -> _Body:
    """Read a chat completion body; a body that is not one is a transient fault (retried).

    Args:
        text: the HTTP body of a 200 reply.
        model: the requested model (used when the body names none).
    """
    try:
        doc = json.loads(text)
    except ValueError:
        shown = " ".join(text[:60].split())
        raise _Transient(f"malformed reply: not JSON ({len(text)} bytes: {shown!r})") from None
    if not isinstance(doc, dict):
        raise _Transient(f"malformed reply: a JSON {type(doc).__name__}, not a chat completion")
    choices = doc.get("choices")
    if not isinstance(choices, list) or not choices or not isinstance(choices[0], dict):
        raise _Transient("malformed reply: a completion without choices")
    message = choices[0].get("message")
    if not isinstance(message, dict) or not isinstance(message.get("content"), (str, type(None))):
        raise _Transient("malformed reply: a choice without a text message")
    usage = doc.get("usage")
    usage = usage if isinstance(usage, dict) else {}
    return _Body(message.get("content") or "", str(doc.get("model") or model), _count(usage, "prompt_tokens"),
                 _count(usage, "completion_tokens"))


def _count(usage: Mapping[str, Any], key: str) -> int:
    try:
        return max(0, int(usage.get(key) or 0))
    except (TypeError, ValueError):
        return 0


class _Transient(Exception):
    """A fault worth retrying.

    Attributes:
        reason: what happened, e.g. ``HTTP 500``.
        retry_after: the server's requested wait, if any.
        kind: ``connect``, ``timeout``, ``http`` or ``malformed``.
        trip: open the breaker at once (a timeout: the next attempt would cost as long again).
    """

    def __init__(self, reason: str, retry_after: float | None = None, kind: str = "malformed", trip: bool = False) -> None:
        super().__init__(reason)
        self.reason = reason
        self.retry_after = retry_after
        self.kind = kind
        self.trip = trip
