"""``LLMDetector``: the paper's deadlock detector, a language model asked about each window.

Per window: the gate picks what to send (or skips the call), the prompt is rendered, the
client answers (cache, retries and backoff behind it), the parser validates. A reply that
fails to parse is answered once with the error stated (a repair); if that fails too, or the
endpoint is unavailable, the fallback detector decides (the rule engine by default, or
``NoDetector``: no deadlock, as the authors' code did). Transport faults of every kind
(HTTP errors, timeouts, dropped connections, malformed replies) end in the fallback, never
in an error; after a few in a row the client's circuit breaker holds requests back and the
window falls back at once (counted as ``breaker_open``). Configuration errors (missing or
rejected key, unknown model) are raised, not hidden. :meth:`LLMDetector.check` asks the
endpoint one tiny question before a run.

Each :class:`~llmdr.detection.Detection` carries in ``info`` the call's numbers
(``llm_calls``, ``prompt_tokens``, ``completion_tokens``, ``cost_usd``, ``cache_hits``,
``retries``, ``repairs``, ``fallbacks``, ``breaker_open``, ``gated``, ``disagreements``,
``latency_s``) and its facts (``prompt`` as ``name@hash``, ``model``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from llmdr.detection import DeadlockDetector, DeadlockGroup, Detection, DetectionWindow, RuleDetector
from llmdr.llm.errors import CircuitOpenError, LLMConfigError, LLMError, LLMUnavailableError, ReplyParseError
from llmdr.llm.gate import Gate, OpenGate
from llmdr.llm.parser import parse_groups
from llmdr.llm.pricing import PriceTable
from llmdr.llm.probe import probe, unavailable_text
from llmdr.llm.prompts import PAPER, PromptTemplate, render, repair_messages
from llmdr.llm.trace import TraceWriter
from llmdr.llm.types import Completion, LLMClient, Message, SamplingParams

COUNTERS = (
    "llm_calls", "prompt_tokens", "completion_tokens", "cost_usd", "cache_hits", "retries",
    "repairs", "fallbacks", "breaker_open", "gated", "disagreements", "latency_s",
)


@dataclass
class _Tally:
    """The numbers of one window's exchanges with the model, and the exchanges for the trace."""

    counts: dict[str, float] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    exchanges: list[dict[str, Any]] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)

    def add(self, key: str, value: float = 1) -> None:
        self.counts[key] += value


def _groups_json(groups: tuple[DeadlockGroup, ...]) -> list[dict[str, Any]]:
    return [g.to_json() for g in groups]


def _same_groups(a: tuple[DeadlockGroup, ...], b: tuple[DeadlockGroup, ...]) -> bool:
    return {(g.agent_ids, g.strategy) for g in a} == {(g.agent_ids, g.strategy) for g in b}


class LLMDetector:
    """A :class:`~llmdr.detection.DeadlockDetector` that asks a language model.

    Args:
        client: the endpoint (wrap it in :class:`~llmdr.llm.cache.CachedClient` to cache).
        prompt: the prompt template (default ``paper``).
        params: sampling parameters; ``json_mode`` also picks the answer format the prompt asks for.
        gate: what to send (default: every window whole).
        fallback: decides when the model cannot (default: the rule engine).
        prices: the cost table.
        trace: where to log every call (optional).
        spec: the detector spec recorded in results.
        preflight: whether :meth:`check` probes the endpoint (``False``: the fallback is wanted).
    """

    name = "llm"

    def __init__(
        self,
        client: LLMClient,
        prompt: PromptTemplate = PAPER,
        params: SamplingParams | None = None,
        gate: Gate | None = None,
        fallback: DeadlockDetector | None = None,
        prices: PriceTable | None = None,
        trace: TraceWriter | None = None,
        spec: str | None = None,
        preflight: bool = True,
    ) -> None:
        self.client = client
        self.prompt = prompt
        self.params = params or SamplingParams()
        self.gate = gate or OpenGate()
        self.fallback = fallback or RuleDetector()
        self.prices = prices or PriceTable()
        self.trace = trace
        self.preflight = preflight
        self.spec = spec or f"llm:model={client.model},prompt={prompt.version},gate={self.gate.name}"
        self._rules = RuleDetector()
        self._lock = threading.Lock()
        self.totals: dict[str, float] = dict.fromkeys(COUNTERS, 0)
        self.totals["windows"] = 0

    def detect(self, window: DetectionWindow) -> Detection:
        """The model's groups for ``window``, or the fallback's; see the module docstring."""
        tally = _Tally()
        reference = self._rules.detect(window)
        sent = self.gate.select(window)
        failure: str | None = None
        groups: tuple[DeadlockGroup, ...] = ()
        if sent.num_candidates == 0:
            tally.add("gated")
            decided_by = f"gate:{self.gate.name}"
        else:
            try:
                groups, decided_by = self._ask(sent, tally), self.name
            except LLMConfigError:
                raise
            except (LLMError, ReplyParseError) as err:
                failure = str(err)
                tally.add("fallbacks")
                tally.add("breaker_open", 1 if isinstance(err, CircuitOpenError) else 0)
                tally.add("retries", getattr(err, "retries", 0))
                groups, decided_by = self.fallback.detect(window).groups, f"fallback:{self.fallback.name}"
        tally.add("disagreements", 0 if _same_groups(groups, reference.groups) else 1)
        info = {**tally.counts, "prompt": self.prompt.version, "model": self.client.model}
        self._record(window, sent, groups, decided_by, reference, tally, failure)
        return Detection(groups, decided_by, info)

    def _ask(self, window: DetectionWindow, tally: _Tally) -> tuple[DeadlockGroup, ...]:
        """Ask, parse; on a bad reply ask once more with the error stated. Raises when both fail."""
        messages = render(self.prompt, window, self.params.json_mode)
        tally.messages = messages
        reply = self._complete(messages, tally)
        try:
            return parse_groups(reply.text, window.agent_ids.tolist())
        except ReplyParseError as err:
            tally.exchanges[-1]["error"] = err.args[0]
            tally.add("repairs")
            repair = repair_messages(messages, reply.text, err.args[0])
            reply = self._complete(repair, tally, request=repair[-1]["content"])
            try:
                return parse_groups(reply.text, window.agent_ids.tolist())
            except ReplyParseError as again:
                tally.exchanges[-1]["error"] = again.args[0]
                raise

    def _complete(self, messages: list[Message], tally: _Tally, request: str | None = None) -> Completion:
        exchange: dict[str, Any] = {"kind": "repair" if request is not None else "ask"}
        if request is not None:
            exchange["request"] = request
        tally.exchanges.append(exchange)
        try:
            reply = self.client.complete(messages, self.params)
        except LLMError as err:
            exchange.update(error=str(err), retries=err.retries)
            raise
        self._count(reply, tally)
        exchange.update(
            reply=reply.text, cached=reply.cached, retries=reply.retries, latency_s=reply.latency_s,
            prompt_tokens=reply.prompt_tokens, completion_tokens=reply.completion_tokens, json_mode=reply.json_mode,
        )
        return reply

    def _count(self, reply: Completion, tally: _Tally) -> None:
        if reply.cached:
            tally.add("cache_hits")
            return
        tally.add("llm_calls")
        tally.add("prompt_tokens", reply.prompt_tokens)
        tally.add("completion_tokens", reply.completion_tokens)
        tally.add("cost_usd", self.prices.cost(self.client.model, reply.prompt_tokens, reply.completion_tokens))
        tally.add("retries", reply.retries)
        tally.add("latency_s", reply.latency_s)

    def _record(
        self, window: DetectionWindow, sent: DetectionWindow, groups: tuple[DeadlockGroup, ...], decided_by: str,
        reference: Detection, tally: _Tally, failure: str | None,
    ) -> None:
        with self._lock:
            for key, value in tally.counts.items():
                self.totals[key] += value
            self.totals["windows"] += 1
        if self.trace is None:
            return
        self.trace.write({
            "time": time.time(), "step": window.start_step, "model": self.client.model,
            "prompt_version": self.prompt.version, "candidates": window.agent_ids.tolist(),
            "sent": sent.agent_ids.tolist(), "messages": tally.messages,
            "reply": tally.exchanges[-1].get("reply", "") if tally.exchanges else "",
            "groups": _groups_json(groups), "decided_by": decided_by, "rules": _groups_json(reference.groups),
            "failure": failure, "exchanges": tally.exchanges, **tally.counts,
        })

    def check(self) -> None:
        """Ask the endpoint one tiny question (not through the cache) unless ``preflight`` is off.

        Raises:
            LLMUnavailableError: it does not answer (one line saying why).
            LLMConfigError: it rejects the key or the model.
        """
        if not self.preflight:
            return
        try:
            probe(self.client, self.params.json_mode)
        except LLMUnavailableError as exc:
            endpoint = str(getattr(self.client, "endpoint", "") or self.client.model)
            raise LLMUnavailableError(unavailable_text(exc, endpoint), exc.retries, exc.fault, exc.reason) from None

    def summary(self) -> Mapping[str, float]:
        """Totals over every window this detector has seen."""
        with self._lock:
            return dict(self.totals)

    def close(self) -> None:
        """Close the client (and its cache) and the trace."""
        self.client.close()
        if self.trace is not None:
            self.trace.close()
