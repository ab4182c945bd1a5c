"""The client side of a language-model call: messages, sampling parameters, completions, ``LLMClient``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

Message = dict[str, str]  # {"role": "system" | "user" | "assistant", "content": str}


@dataclass(frozen=True)
class SamplingParams:
    """Everything besides the model and the messages that decides a reply (part of the cache key).

    Attributes:
        temperature: sampling temperature; 0 is (near) deterministic.
        seed: sampling seed, for servers that honour it.
        max_tokens: the reply's token limit.
        json_mode: ask for ``response_format={"type": "json_object"}`` where the server supports it.
    """

    temperature: float = 0.0
    seed: int | None = 0
    max_tokens: int = 1024
    json_mode: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.temperature <= 2.0:
            raise ValueError(f"temperature must be in [0, 2], got {self.temperature}")
        if self.max_tokens < 1:
            raise ValueError(f"max_tokens must be positive, got {self.max_tokens}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Completion:
    """One reply and what it cost.

    Attributes:
        text: the assistant message (empty when the server sent none).
        model: the model that answered, as the server names it.
        prompt_tokens, completion_tokens: token counts reported by the server (0 if not reported).
        latency_s: wall time of the successful request (0 for a cache hit).
        retries: failed attempts before this one.
        cached: served from the on-disk cache, no request made.
        json_mode: whether ``response_format`` JSON was actually used.
    """

    text: str
    model: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    retries: int = 0
    cached: bool = False
    json_mode: bool = False


@runtime_checkable
class LLMClient(Protocol):
    """A chat-completion endpoint. Implementations are safe to share between threads."""

    model: str

    def complete(self, messages: Sequence[Message], params: SamplingParams) -> Completion:
        """Send ``messages``; raise :class:`~llmdr.llm.errors.LLMError` when no reply can be had."""
        ...

    def close(self) -> None:
        """Release connections, files and loaded models."""
        ...
