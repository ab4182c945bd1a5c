"""Errors of the LLM subsystem. Messages never contain an API key (see :mod:`llmdr.llm.redact`)."""

from __future__ import annotations

from llmdr.errors import LlmdrError


class LLMError(LlmdrError):
    """A language-model call failed. ``retries`` is how many times it was retried first."""

    def __init__(self, message: str, retries: int = 0) -> None:
        super().__init__(message)
        self.retries = retries


class LLMConfigError(LLMError):
    """The call cannot work as configured: missing key, rejected key, unknown model, missing package.

    Not a transient fault: the detector lets it propagate instead of falling back.
    """


class LLMUnavailableError(LLMError):
    """The endpoint did not answer usefully after every retry (429, 5xx, timeouts, dropped
    connections, malformed replies).

    Attributes:
        fault: the last fault: ``connect``, ``timeout``, ``http``, ``malformed`` or ``circuit``.
        reason: its description, e.g. ``HTTP 500``.
    """

    def __init__(self, message: str, retries: int = 0, fault: str = "", reason: str = "") -> None:
        super().__init__(message, retries)
        self.fault = fault
        self.reason = reason or message


class CircuitOpenError(LLMUnavailableError):
    """No request was made: the endpoint's circuit breaker is open after consecutive failures."""


class ReplyParseError(LlmdrError, ValueError):
    """A model's reply is not a valid deadlock answer. ``reply`` holds the offending text."""

    def __init__(self, message: str, reply: str) -> None:
        super().__init__(message)
        self.reply = reply

    def __str__(self) -> str:
        shown = self.reply if len(self.reply) <= 300 else self.reply[:300] + "..."
        return f"{self.args[0]} (reply: {shown!r})"
