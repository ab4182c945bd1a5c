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

What one prompt covers is the scope (:mod:`llmdr.llm.scope`): the whole window the gate
sends (``fleet``, the paper's single prompt), or one prompt per deadlock neighbourhood
(``neighbourhood``), the neighbourhoods asked in parallel (at most ``max_in_flight`` at once).
Each neighbourhood is answered on its own: a bad reply is repaired, then falls back, for that
neighbourhood only. The window's groups are the neighbourhoods' groups, ordered as the rule
engine orders its own (by each group's first stalled member; never in order of completion);
its counters are the sums over every request.

Each :class:`~llmdr.detection.Detection` carries in ``info`` the window's numbers
(``llm_calls``, ``prompt_tokens``, ``completion_tokens``, ``cost_usd``, ``cache_hits``,
``retries``, ``repairs``, ``fallbacks`` (neighbourhoods that fell back), ``breaker_open``,
``gated`` (1 when no call was needed), ``disagreements``, ``latency_s``, ``prompts`` (the
windows asked about: neighbourhoods, or 1 in fleet scope)) and its facts (``prompt`` as
``name@hash``, ``model``, ``scope``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from llmdr.detection import DeadlockDetector, DeadlockGroup, Detection, DetectionWindow, RuleDetector, deadlocked_mask
from llmdr.llm.errors import CircuitOpenError, LLMConfigError, LLMError, LLMUnavailableError, ReplyParseError
from llmdr.llm.gate import Gate, OpenGate
from llmdr.llm.parser import parse_groups
from llmdr.llm.pricing import PriceTable
from llmdr.llm.probe import probe, unavailable_text
from llmdr.llm.prompts import PAPER, PromptTemplate, render, repair_messages
from llmdr.llm.scope import NeighbourhoodScope, Scope
from llmdr.llm.trace import TraceWriter
from llmdr.llm.types import Completion, LLMClient, Message, SamplingParams

COUNTERS = (
    "llm_calls", "prompt_tokens", "completion_tokens", "cost_usd", "cache_hits", "retries",
    "repairs", "fallbacks", "breaker_open", "gated", "disagreements", "latency_s", "prompts",
)


@dataclass
class _Tally:
    """The numbers of one window's exchanges with the model, and the exchanges for the trace."""

    counts: dict[str, float] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    exchanges: list[dict[str, Any]] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)

    def add(self, key: str, value: float = 1) -> None:
        self.counts[key] += value


@dataclass(frozen=True)
class _Answer:
    """What one prompt's window got: its groups, who decided, why it fell back, its exchanges."""

    window: DetectionWindow
    groups: tuple[DeadlockGroup, ...]
    decided_by: str
    failure: str | None
    tally: _Tally


def _merge(answers: Sequence[_Answer]) -> _Tally:
    """One tally for the window: counts summed, exchanges in answer order, each with its index."""
    total = _Tally()
    for i, answer in enumerate(answers):
        for key, value in answer.tally.counts.items():
            total.add(key, value)
        total.exchanges += [{**x, "neighbourhood": i} for x in answer.tally.exchanges]
    total.messages = answers[0].tally.messages if answers else []
    return total


def _merged_groups(answers: Sequence[_Answer]) -> tuple[DeadlockGroup, ...]:
    """Every answer's groups; those of several answers in the rule engine's order, by each group's
    first stalled member (its first member when none is stalled), whatever order they came in."""
    if len(answers) <= 1:
        return answers[0].groups if answers else ()
    stalled = {int(a) for ans in answers for a in ans.window.agent_ids[deadlocked_mask(ans.window)]}
    groups = [g for ans in answers for g in ans.groups]
    return tuple(sorted(groups, key=lambda g: min((a for a in g.agent_ids if a in stalled), default=g.agent_ids[0])))


def _decided_by(answers: Sequence[_Answer]) -> str:
    """``llm``, ``fallback:NAME``, or ``llm+fallback:NAME`` when some neighbourhoods fell back."""
    names = sorted({a.decided_by for a in answers}, key=lambda n: n != "llm")
    return "+".join(names)


def _groups_json(groups: tuple[DeadlockGroup, ...]) -> list[dict[str, Any]]:
    return [g.to_json() for g in groups]


def _answer_json(answer: _Answer) -> dict[str, Any]:
    """One prompt's part of a trace record."""
    return {
        "agents": answer.window.agent_ids.tolist(), "groups": _groups_json(answer.groups),
        "decided_by": answer.decided_by, "failure": answer.failure,
    }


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
        scope: what one prompt covers (default: one deadlock neighbourhood).
        max_in_flight: the most prompts of one window asked at once.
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
        scope: Scope | None = None,
        max_in_flight: int = 4,
    ) -> None:
        if max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
        self.client = client
        self.prompt = prompt
        self.params = params or SamplingParams()
        self.gate = gate or OpenGate()
        self.fallback = fallback or RuleDetector()
        self.prices = prices or PriceTable()
        self.trace = trace
        self.preflight = preflight
        self.scope = scope or NeighbourhoodScope()
        self.max_in_flight = max_in_flight
        self.spec = spec or f"llm:model={client.model},prompt={prompt.version},gate={self.gate.name},scope={self.scope.name}"
        self._rules = RuleDetector()
        self._lock = threading.Lock()
        self.totals: dict[str, float] = dict.fromkeys(COUNTERS, 0)
        self.totals["windows"] = 0

    def detect(self, window: DetectionWindow) -> Detection:
        """The model's groups for ``window``, or the fallback's; see the module docstring."""
        reference = self._rules.detect(window)
        sent = self.gate.select(window)
        answers = self._answer_all(self.scope.split(sent))
        tally = _merge(answers)
        if answers:
            decided_by = _decided_by(answers)
        else:
            tally.add("gated")
            decided_by = f"gate:{self.gate.name}" if sent.num_candidates == 0 else f"scope:{self.scope.name}"
        groups = _merged_groups(answers)
        tally.add("disagreements", 0 if _same_groups(groups, reference.groups) else 1)
        info = {**tally.counts, "prompt": self.prompt.version, "model": self.client.model, "scope": self.scope.name}
        self._record(window, sent, answers, groups, decided_by, reference, tally)
        return Detection(groups, decided_by, info)

    def _answer_all(self, parts: Sequence[DetectionWindow]) -> list[_Answer]:
        """Each part answered, in parallel when there are several; in the parts' order."""
        if len(parts) <= 1 or self.max_in_flight == 1:
            return [self._answer(p) for p in parts]
        with ThreadPoolExecutor(min(self.max_in_flight, len(parts)), thread_name_prefix="llmdr-llm") as pool:
            return list(pool.map(self._answer, parts))

    def _answer(self, part: DetectionWindow) -> _Answer:
        """The model's groups for one prompt's window, or the fallback's for it (config errors raise)."""
        tally = _Tally()
        tally.add("prompts")
        try:
            return _Answer(part, self._ask(part, tally), self.name, None, tally)
        except LLMConfigError:
            raise
        except (LLMError, ReplyParseError) as err:
            tally.add("fallbacks")
            tally.add("breaker_open", 1 if isinstance(err, CircuitOpenError) else 0)
            tally.add("retries", getattr(err, "retries", 0))
            return _Answer(part, self.fallback.detect(part).groups, f"fallback:{self.fallback.name}", str(err), tally)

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
        self, window: DetectionWindow, sent: DetectionWindow, answers: Sequence[_Answer],
        groups: tuple[DeadlockGroup, ...], decided_by: str, reference: Detection, tally: _Tally,
    ) -> None:
        with self._lock:
            for key, value in tally.counts.items():
                self.totals[key] += value
            self.totals["windows"] += 1
        if self.trace is None:
            return
        failures = [a.failure for a in answers if a.failure is not None]
        self.trace.write({
            "time": time.time(), "step": window.start_step, "model": self.client.model,
            "prompt_version": self.prompt.version, "scope": self.scope.name, "candidates": window.agent_ids.tolist(),
            "sent": sent.agent_ids.tolist(), "messages": tally.messages,
            "reply": tally.exchanges[-1].get("reply", "") if tally.exchanges else "",
            "groups": _groups_json(groups), "decided_by": decided_by, "rules": _groups_json(reference.groups),
            "failure": "; ".join(failures) if failures else None, "exchanges": tally.exchanges,
            "neighbourhoods": [_answer_json(a) for a in answers], **tally.counts,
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
