"""``OpenAIClient``: any OpenAI-compatible chat endpoint through the official ``openai`` SDK.

OpenAI itself, vLLM, Ollama, llama.cpp's server, LM Studio: pass ``base_url``. The SDK's own
retries are off; this module retries 429, 5xx, timeouts and dropped connections with
exponential backoff and jitter, honouring ``Retry-After``, and counts every retry. The
SDK is imported when a client is made, never when llmdr is imported.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from llmdr.llm.errors import LLMConfigError, LLMError, LLMUnavailableError
from llmdr.llm.redact import redact
from llmdr.llm.retry import RETRY_STATUSES, Backoff, RetryPolicy, retry_after_seconds
from llmdr.llm.types import Completion, Message, SamplingParams

DEFAULT_KEY_ENV = "OPENAI_API_KEY"
OPENAI_HOST = "api.openai.com"
LOCAL_PLACEHOLDER_KEY = "no-key-needed"  # local servers ignore the key, the SDK insists on one


def import_openai() -> Any:
    """The ``openai`` module, or :class:`LLMConfigError` saying how to install it."""
    try:
        import openai
    except ImportError:
        raise LLMConfigError("the LLM detector needs the openai SDK: pip install 'llmdr[llm]'") from None
    return openai


def resolve_api_key(base_url: str | None, key_env: str) -> str:
    """The key from ``$key_env``; for a non-OpenAI ``base_url`` a placeholder when it is unset.

    Raises :class:`LLMConfigError` when OpenAI itself is the endpoint and the variable is unset.
    """
    key = os.environ.get(key_env, "").strip()
    if key:
        return key
    if base_url is None or OPENAI_HOST in base_url:
        raise LLMConfigError(
            f"no API key: the environment variable {key_env} is not set. Export it, name another "
            f"variable with --api-key-env, or point --base-url at a local server"
        )
    return LOCAL_PLACEHOLDER_KEY


class OpenAIClient:
    """An :class:`~llmdr.llm.types.LLMClient` on the ``openai`` SDK; safe to share between threads.

    Args:
        model: the model name the endpoint knows, e.g. ``gpt-4o`` or ``qwen2.5-7b-instruct``.
        base_url: the endpoint (``None`` = OpenAI), e.g. ``http://localhost:8000/v1``.
        api_key_env: the environment variable that holds the key.
        timeout: seconds per request.
        retry: when and how long to retry.
        max_in_flight: the most requests this client has open at once.
    """

    def __init__(
        self,
        model: str,
        base_url: str | None = None,
        api_key_env: str = DEFAULT_KEY_ENV,
        timeout: float = 60.0,
        retry: RetryPolicy | None = None,
        max_in_flight: int = 4,
    ) -> None:
        if max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.model = model
        self.base_url = base_url
        self.endpoint = base_url or f"https://{OPENAI_HOST}/v1"
        self.retry = retry or RetryPolicy()
        key = resolve_api_key(base_url, api_key_env)
        self.secrets: tuple[str, ...] = (key,) if key != LOCAL_PLACEHOLDER_KEY else ()
        self._openai = import_openai()
        self._sdk = self._openai.OpenAI(api_key=key, base_url=base_url, timeout=timeout, max_retries=0)
        self._slots = threading.BoundedSemaphore(max_in_flight)
        self._backoff = Backoff(self.retry)
        self.json_supported: bool | None = None  # unknown until the server accepts or refuses it

    def complete(self, messages: Sequence[Message], params: SamplingParams) -> Completion:
        """One reply, retrying transient faults; raises :class:`LLMError` subclasses otherwise."""
        retries = 0
        while True:
            try:
                return self._attempt(messages, params, retries)
            except _Transient as fault:
                if retries >= self.retry.max_retries:
                    raise LLMUnavailableError(
                        f"{self.endpoint}: {fault.reason}; gave up after {retries + 1} attempts", retries
                    ) from None
                time.sleep(self._backoff.delay(retries, fault.retry_after))
                retries += 1

    def _attempt(self, messages: Sequence[Message], params: SamplingParams, retries: int) -> Completion:
        use_json = params.json_mode and self.json_supported is not False
        t0 = time.perf_counter()
        try:
            with self._slots:
                resp = self._sdk.chat.completions.create(**self._request(messages, params, use_json))
        except self._openai.APIStatusError as exc:
            if use_json and self.json_supported is None and exc.status_code in (400, 422):
                self.json_supported = False  # the server refuses response_format: ask again without it
                return self._attempt(messages, params, retries)
            raise self._status_error(exc, retries) from None
        except self._openai.APITimeoutError:
            raise _Transient("request timed out") from None
        except self._openai.APIConnectionError as exc:
            raise _Transient(f"connection failed ({self._cause(exc)})") from None
        except self._openai.OpenAIError as exc:  # e.g. a body the SDK cannot read
            raise LLMError(f"{self.endpoint}: unusable response ({type(exc).__name__})", retries) from None
        if use_json:
            self.json_supported = True
        return self._completion(resp, time.perf_counter() - t0, retries, use_json)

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

    def _completion(self, resp: Any, latency: float, retries: int, use_json: bool) -> Completion:
        choices = getattr(resp, "choices", None) or []
        message = getattr(choices[0], "message", None) if choices else None
        text = str(getattr(message, "content", None) or "")
        usage = getattr(resp, "usage", None)
        return Completion(
            text=text,
            model=str(getattr(resp, "model", None) or self.model),
            prompt_tokens=int(getattr(usage, "prompt_tokens", 0) or 0),
            completion_tokens=int(getattr(usage, "completion_tokens", 0) or 0),
            latency_s=latency,
            retries=retries,
            json_mode=use_json,
        )

    def _status_error(self, exc: Any, retries: int) -> Exception:
        """Map an HTTP error to a transient fault (retried) or a clear, key-free :class:`LLMError`."""
        status = int(exc.status_code)
        detail = redact(str(getattr(exc, "message", "") or ""), self.secrets)[:200]
        if status == 429 and getattr(exc, "code", None) == "insufficient_quota":
            return LLMConfigError(f"{self.endpoint}: HTTP 429 insufficient quota: {detail}", retries)
        if status in RETRY_STATUSES or status >= 500:
            headers: Mapping[str, str] = dict(exc.response.headers) if getattr(exc, "response", None) is not None else {}
            return _Transient(f"HTTP {status}", retry_after_seconds(headers))
        if status in (401, 403):
            return LLMConfigError(f"{self.endpoint}: HTTP {status}, the API key was rejected; check the key variable", retries)
        if status == 404:
            return LLMConfigError(f"{self.endpoint}: HTTP 404, no model {self.model!r} or no chat endpoint there", retries)
        return LLMError(f"{self.endpoint}: HTTP {status}: {detail}", retries)

    def _cause(self, exc: BaseException) -> str:
        cause = exc.__cause__ or exc.__context__
        text = type(cause).__name__ if cause is not None else "no response"
        return redact(text, self.secrets)

    def list_models(self) -> list[str]:
        """Model names the endpoint lists (``GET /models``); empty when it has no such route."""
        try:
            return sorted(m.id for m in self._sdk.models.list())
        except self._openai.APIError:
            return []

    def close(self) -> None:
        """Close the HTTP connection pool."""
        self._sdk.close()


class _Transient(Exception):
    """A fault worth retrying; ``retry_after`` is the server's requested wait, if any."""

    def __init__(self, reason: str, retry_after: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.retry_after = retry_after
