"""``LLMSettings``: the one validated configuration of an LLM detector, and building it.

The detector spec ``llm:KEY=VALUE,...`` (as in ``--detector llm:model=gpt-4o,scope=fleet``
or a result file's ``config.detector``) maps onto these fields. :meth:`LLMSettings.spec`
writes the settings that decide an answer, with the prompt as ``name@hash``; reading a
spec whose prompt hash differs from the current template raises, so a result is never
silently re-run with another prompt.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from llmdr.detection import DeadlockDetector, NoDetector, RuleDetector
from llmdr.llm.breaker import CircuitBreaker
from llmdr.llm.cache import CachedClient, ReplyCache
from llmdr.llm.detector import LLMDetector
from llmdr.llm.errors import LLMError
from llmdr.llm.gate import GATES, make_gate
from llmdr.llm.local import GgufClient, is_gguf
from llmdr.llm.openai_client import DEFAULT_KEY_ENV, OpenAIClient
from llmdr.llm.pricing import PriceTable, load_prices
from llmdr.llm.prompts import PROMPTS, get_prompt
from llmdr.llm.retry import RetryPolicy
from llmdr.llm.scope import SCOPES, make_scope
from llmdr.llm.trace import TraceWriter
from llmdr.llm.types import LLMClient, SamplingParams
from llmdr.outputs import check_output_path
from llmdr.specs import parse_options

FALLBACKS = ("rules", "none")
DEFAULT_MODEL = "gpt-4o"
_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")
# settings written into the spec (those that decide the answer), besides model and prompt; the
# endpoint URL is left out: it names a deployment, not a model, and may carry tokens
_SPEC_KEYS = ("gate", "scope", "fallback", "temperature", "seed", "max_tokens", "json_mode")


@dataclass(frozen=True)
class LLMSettings:
    """Everything that configures the LLM detector.

    Attributes:
        model: the model name, or ``gguf:PATH`` for a local GGUF file run in-process.
        base_url: an OpenAI-compatible endpoint (``None`` = OpenAI).
        api_key_env: the environment variable holding the API key. ``None``: ``$OPENAI_API_KEY``
            for OpenAI's API, no key for any other endpoint (a key is sent elsewhere only when named).
        prompt: ``paper`` or ``digest``.
        gate: ``none`` (ask about every window) or ``rules`` (only windows with rule-engine suspects).
        scope: what one prompt covers: ``neighbourhood`` (the default: one prompt per cluster of
            rule-engine suspects and their neighbours, asked in parallel; windows without a suspect
            make no call, so the gate changes nothing) or ``fleet`` (the paper: one prompt with
            every agent the gate sends). See :mod:`llmdr.llm.scope`.
        fallback: ``rules`` or ``none``: who decides when the model cannot.
        cache: use the on-disk reply cache.
        cache_dir: its directory (default: see :func:`~llmdr.llm.cache.default_cache_dir`).
        trace: a JSONL file to log every call to.
        timeout: seconds per request.
        max_retries, base_delay, max_delay: retry policy (see :class:`~llmdr.llm.retry.RetryPolicy`).
        breaker_threshold, breaker_cooldown: consecutive failed attempts that open the circuit
            breaker, and seconds it stays open first (see :class:`~llmdr.llm.breaker.CircuitBreaker`).
        preflight: probe the endpoint before a run and stop if it does not answer (``False``:
            run anyway, the fallback deciding while it is down).
        temperature, seed, max_tokens, json_mode: sampling (see :class:`~llmdr.llm.types.SamplingParams`).
        max_in_flight: the most concurrent requests of one client (and of one window's neighbourhoods).
        prices: a JSON price table overriding the built-in one.
        n_ctx, threads: context size and CPU threads of a ``gguf:`` model.
    """

    model: str = DEFAULT_MODEL
    base_url: str | None = None
    api_key_env: str | None = None
    prompt: str = "paper"
    gate: str = "none"
    scope: str = "neighbourhood"
    fallback: str = "rules"
    cache: bool = True
    cache_dir: str | None = None
    trace: str | None = None
    timeout: float = 60.0
    max_retries: int = 4
    base_delay: float = 0.5
    max_delay: float = 20.0
    breaker_threshold: int = 3
    breaker_cooldown: float = 30.0
    preflight: bool = True
    temperature: float = 0.0
    seed: int | None = 0
    max_tokens: int = 1024
    json_mode: bool = True
    max_in_flight: int = 4
    prices: str | None = None
    n_ctx: int = 8192
    threads: int = 0

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError("model must not be empty")
        if self.prompt not in PROMPTS:
            raise ValueError(f"prompt must be one of {sorted(PROMPTS)}, got {self.prompt!r}")
        if self.gate not in GATES:
            raise ValueError(f"gate must be one of {sorted(GATES)}, got {self.gate!r}")
        if self.scope not in SCOPES:
            raise ValueError(f"scope must be one of {sorted(SCOPES)}, got {self.scope!r}")
        if self.fallback not in FALLBACKS:
            raise ValueError(f"fallback must be one of {FALLBACKS}, got {self.fallback!r}")
        if self.timeout <= 0:
            raise ValueError(f"timeout must be positive, got {self.timeout}")
        if self.max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {self.max_in_flight}")
        self.retry_policy()
        self.breaker()
        self.sampling()

    def retry_policy(self) -> RetryPolicy:
        return RetryPolicy(self.max_retries, self.base_delay, self.max_delay)

    def breaker(self) -> CircuitBreaker:
        """A fresh circuit breaker with these settings."""
        return CircuitBreaker(self.breaker_threshold, self.breaker_cooldown, max(600.0, self.breaker_cooldown))

    def sampling(self) -> SamplingParams:
        return SamplingParams(self.temperature, self.seed, self.max_tokens, self.json_mode)

    def spec(self) -> str:
        """``llm:model=...,prompt=name@hash,...``: the settings that decide the answers."""
        parts = [f"model={self.model}", f"prompt={get_prompt(self.prompt).version}"]
        parts += [f"{k}={_text(getattr(self, k))}" for k in _SPEC_KEYS if getattr(self, k) is not None]
        return "llm:" + ",".join(parts)

    @classmethod
    def from_spec(cls, arg: str, **overrides: Any) -> LLMSettings:
        """Settings from the part of a spec after ``llm:`` (``KEY=VALUE,...``), then ``overrides``."""
        raw = {**parse_options(arg), **{k: v for k, v in overrides.items() if v is not None}}
        known = {f.name: str(f.type) for f in fields(cls)}
        unknown = sorted(set(raw) - set(known))
        if unknown:
            raise ValueError(f"unknown llm detector settings {unknown}; known: {', '.join(known)}")
        values = {k: _coerce(k, v, known[k]) for k, v in raw.items()}
        if isinstance(values.get("prompt"), str) and "@" in values["prompt"]:
            values["prompt"] = _check_prompt_version(values["prompt"])
        return cls(**values)


def _text(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _coerce(key: str, value: Any, kind: str) -> Any:
    """A spec value as the field's type; ``ValueError`` naming the key otherwise."""
    text = str(value).strip()
    if kind == "bool":
        if isinstance(value, bool):
            return value
        if text.lower() in _TRUE + _FALSE:
            return text.lower() in _TRUE
        raise ValueError(f"{key} must be true or false, got {value!r}")
    if "None" in kind and text.lower() in ("", "none", "null"):
        return None
    try:
        if kind.startswith("int"):
            return int(text)
        if kind.startswith("float"):
            return float(text)
    except ValueError:
        raise ValueError(f"{key} must be a number, got {value!r}") from None
    return text


def _check_prompt_version(value: str) -> str:
    name, _, digest = value.partition("@")
    current = get_prompt(name)
    if digest and digest != current.hash:
        raise ValueError(f"prompt {value} was recorded, but the current {name!r} template is {current.version}")
    return name


def build_client(settings: LLMSettings) -> LLMClient:
    """The endpoint client (a local GGUF or an OpenAI-compatible server), wrapped in the cache if on."""
    inner: LLMClient
    if is_gguf(settings.model):
        inner = GgufClient(settings.model, settings.n_ctx, settings.threads)
    else:
        inner = OpenAIClient(
            settings.model, settings.base_url, settings.api_key_env, settings.timeout,
            settings.retry_policy(), settings.max_in_flight, settings.breaker(),
        )
    if not settings.cache:
        return inner
    return CachedClient(inner, ReplyCache(settings.cache_dir))


def build_fallback(name: str) -> DeadlockDetector:
    """``rules`` -> the rule engine, ``none`` -> never a deadlock."""
    return RuleDetector() if name == "rules" else NoDetector()


def build_detector(settings: LLMSettings, client: LLMClient | None = None) -> LLMDetector:
    """The configured :class:`LLMDetector`; ``client`` replaces the one the settings describe."""
    client = client or build_client(settings)
    secrets = key_secrets(settings)
    prices = load_prices(settings.prices) if settings.prices else PriceTable()
    trace = TraceWriter(Path(settings.trace), secrets) if settings.trace else None
    return LLMDetector(
        client, get_prompt(settings.prompt), settings.sampling(), make_gate(settings.gate),
        build_fallback(settings.fallback), prices, trace, settings.spec(), settings.preflight,
        make_scope(settings.scope), settings.max_in_flight,
    )


def key_secrets(settings: LLMSettings) -> tuple[str, ...]:
    """The values of the key variables (the one named and ``$OPENAI_API_KEY``), to be masked everywhere."""
    names = {DEFAULT_KEY_ENV, *([settings.api_key_env] if settings.api_key_env else [])}
    return tuple(sorted({v for n in names if (v := os.environ.get(n, "").strip())}))


def detector_from_spec(arg: str) -> LLMDetector:
    """The detector of ``llm:ARG`` (registered with :mod:`llmdr.registry`)."""
    return build_detector(LLMSettings.from_spec(arg))


def is_llm_spec(detector: str) -> bool:
    """Whether a detector spec selects the LLM detector (``llm`` or ``llm:...``)."""
    return detector.split(":", 1)[0].strip() == "llm"


def detector_from_options(detector: str, **overrides: Any) -> LLMDetector:
    """The detector of an ``llm`` spec with single settings overridden, ready to run.

    The trace path is checked and the endpoint probed (unless ``preflight`` is off) before
    it is returned, so that nothing runs against an endpoint that does not answer.

    Args:
        detector: the spec, ``llm`` or ``llm:KEY=VALUE,...``.
        overrides: :class:`LLMSettings` fields (``None`` = not given: the spec's value, else the
            default, stands); paths are taken as their text.

    Returns:
        The detector; close it when done.

    Raises:
        ValueError: not an ``llm`` spec, a bad setting, or a trace path that cannot be written.
        LLMError: the endpoint does not answer, or rejects the key or the model.
    """
    if not is_llm_spec(detector):
        raise ValueError(f"{detector!r} is not an llm detector spec (llm or llm:KEY=VALUE,...)")
    values = {k: (str(v) if isinstance(v, Path) else v) for k, v in overrides.items()}
    settings = LLMSettings.from_spec(detector.partition(":")[2], **values)
    if settings.trace is not None:
        check_output_path(settings.trace, None, "--trace")
    built = build_detector(settings)
    try:
        built.check()
    except LLMError:
        built.close()
        raise
    return built


def usage_line(summary: Mapping[str, float]) -> str:
    """One line of what an LLM detector's calls cost (from :meth:`LLMDetector.summary`)."""
    return (
        f"llm: {int(summary.get('windows', 0))} windows, {int(summary.get('llm_calls', 0))} calls, "
        f"{int(summary.get('cache_hits', 0))} cache hits, {int(summary.get('gated', 0))} skipped by the gate, "
        f"{int(summary.get('prompt_tokens', 0))}+{int(summary.get('completion_tokens', 0))} tokens, "
        f"${summary.get('cost_usd', 0.0):.4f}, {int(summary.get('retries', 0))} retries, "
        f"{int(summary.get('repairs', 0))} repairs, {int(summary.get('fallbacks', 0))} fallbacks "
        f"({int(summary.get('breaker_open', 0))} with the circuit open), "
        f"{summary.get('latency_s', 0.0):.1f} s"
    )
