"""Does the endpoint answer? One tiny request, sent before a run starts (``llmdr run``,
``llmdr bench``, ``llmdr llm check``), bypassing the reply cache.

A run against an endpoint that does not answer stops before its first episode with one
line saying why, unless the fallback is wanted (``preflight=false``).
"""

from __future__ import annotations

from llmdr.llm.errors import LLMUnavailableError
from llmdr.llm.types import Completion, LLMClient, Message, SamplingParams

PROBE: list[Message] = [
    {"role": "system", "content": "You answer with JSON only."},
    {"role": "user", "content": 'Reply with exactly this JSON object: {"ok": true}'},
]
PROBE_TOKENS = 20


def uncached(client: LLMClient) -> LLMClient:
    """The client behind a :class:`~llmdr.llm.cache.CachedClient` (``client`` itself otherwise)."""
    inner = getattr(client, "inner", None)
    return inner if inner is not None else client


def probe(client: LLMClient, json_mode: bool = True) -> Completion:
    """Send the probe through ``client`` (not its cache).

    Args:
        client: the endpoint.
        json_mode: ask for JSON mode (the detector's setting), so the probe also learns whether the
            server supports it.

    Returns:
        The reply (any completion counts as an answer).

    Raises:
        LLMError: no answer; :class:`~llmdr.llm.errors.LLMConfigError` for a rejected key or model.
    """
    return uncached(client).complete(PROBE, SamplingParams(max_tokens=PROBE_TOKENS, json_mode=json_mode))


def unavailable_text(exc: LLMUnavailableError, endpoint: str) -> str:
    """One line saying why the endpoint does not answer, e.g. ``no server at URL (...)``."""
    attempts = exc.retries + 1
    detail = f"{exc.reason}, {attempts} attempt{'s' if attempts > 1 else ''}"
    if exc.fault == "connect":
        return f"no server at {endpoint} ({detail})"
    return f"{endpoint} does not answer ({detail})"
