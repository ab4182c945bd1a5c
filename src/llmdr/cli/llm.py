"""``llmdr llm check`` and ``llmdr llm fake-server``, and the LLM options of ``llmdr run``.

:class:`LlmOptions` holds ``llmdr run``'s LLM flags and builds the detector from them
(:func:`llmdr.llm.detector_from_options`): every flag left unset keeps the value of the
``llm:...`` spec, or the default of :class:`~llmdr.llm.LLMSettings`.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar

import typer

from llmdr import ui
from llmdr.cli.options import flag
from llmdr.llm import (
    LLMDetector,
    LLMError,
    LLMSettings,
    LLMUnavailableError,
    SamplingParams,
    build_client,
    detector_from_options,
    is_llm_spec,
    key_secrets,
)
from llmdr.llm.probe import PROBE, PROBE_TOKENS, unavailable_text, uncached
from llmdr.llm.redact import redact
from llmdr.ui import make_console

NO_PREFLIGHT_HINT = "--no-llm-preflight (or --detector llm:preflight=false) runs anyway, the fallback deciding"
HELP = "The LLM deadlock detector: check an endpoint, serve a fake one."

console = make_console()


@dataclass(frozen=True)
class LlmOptions:
    """``llmdr run``'s LLM detector options (``None``: not given); they build the detector."""

    PANEL: ClassVar[str] = "LLM detector (with --detector llm)"

    model: Annotated[str | None, typer.Option("--model", help="model name, or gguf:PATH for a local GGUF file (default: gpt-4o)")] = None
    base_url: Annotated[str | None, typer.Option("--base-url", help="OpenAI-compatible endpoint, e.g. http://localhost:8000/v1 (default: OpenAI)")] = None
    api_key_env: Annotated[str | None, typer.Option("--api-key-env", help="environment variable holding the API key; default: OPENAI_API_KEY for the OpenAI API only, no key for any other --base-url")] = None
    prompt: Annotated[str | None, typer.Option("--prompt", help="paper | digest (default: paper)")] = None
    gate: Annotated[str | None, typer.Option("--gate", help="none | rules: ask only about windows with rule-engine suspects (default: none)")] = None
    llm_scope: Annotated[str | None, typer.Option("--llm-scope", help="neighbourhood | fleet: one prompt per cluster of stalled agents, asked in parallel, or the paper's one prompt with every agent (default: neighbourhood)")] = None
    fallback: Annotated[str | None, typer.Option("--fallback", help="rules | none: who decides when the model cannot (default: rules)")] = None
    cache: Annotated[bool | None, typer.Option("--cache/--no-cache", help="on-disk reply cache (default: on)")] = None
    cache_dir: Annotated[Path | None, typer.Option("--cache-dir", help="reply cache directory (default: $LLMDR_CACHE or ~/.cache/llmdr)")] = None
    trace: Annotated[Path | None, typer.Option("--trace", help="JSONL file logging every model call")] = None
    llm_timeout: Annotated[float | None, typer.Option("--llm-timeout", help="seconds per model request (default: 60)")] = None
    llm_preflight: Annotated[bool | None, typer.Option("--llm-preflight/--no-llm-preflight", help="check that the endpoint answers before the first episode; --no-llm-preflight runs anyway, the fallback deciding while it is down (default: check)")] = None

    def settings(self) -> dict[str, Any]:
        """The options given, as :class:`~llmdr.llm.LLMSettings` fields."""
        renamed = {"llm_timeout": "timeout", "llm_preflight": "preflight", "llm_scope": "scope"}
        return {renamed.get(k, k): v for k, v in asdict(self).items() if v is not None}

    def detector(self, spec: str) -> LLMDetector | None:
        """The LLM detector for ``--detector spec``, probed; ``None`` for any other detector.

        Raises:
            ValueError: LLM options without the LLM detector, or a bad setting or ``--trace`` path.
            LLMError: the endpoint does not answer (the message says how to run anyway), or
                rejects the key or the model.
        """
        if not is_llm_spec(spec):
            given = [flag(LlmOptions, k) for k, v in asdict(self).items() if v is not None]
            if given:
                raise ValueError(f"{', '.join(given)} need --detector llm")
            return None
        show_llm_warnings()
        try:
            return detector_from_options(spec, **self.settings())
        except LLMUnavailableError as exc:
            raise LLMUnavailableError(f"{exc}; {NO_PREFLIGHT_HINT}", exc.retries, exc.fault, exc.reason) from None


class _ConsoleWarnings(logging.Handler):
    """Prints the LLM package's warnings (e.g. an unusable reply cache) as ``warning: ...`` lines."""

    def emit(self, record: logging.LogRecord) -> None:
        ui.warning(console, record.getMessage())


_WARNINGS = _ConsoleWarnings(logging.WARNING)


def show_llm_warnings() -> None:
    """Route warnings of ``llmdr.llm`` to the terminal (once; idempotent)."""
    logger = logging.getLogger("llmdr.llm")
    if _WARNINGS not in logger.handlers:
        logger.addHandler(_WARNINGS)


def check(
    model: Annotated[str, typer.Option(help="model name, or gguf:PATH")] = "gpt-4o",
    base_url: Annotated[str | None, typer.Option(help="OpenAI-compatible endpoint (default: OpenAI)")] = None,
    api_key_env: Annotated[str | None, typer.Option(help="environment variable holding the API key; default: OPENAI_API_KEY for the OpenAI API only")] = None,
    timeout: Annotated[float, typer.Option(help="seconds per request")] = 30.0,
) -> None:
    """Send one tiny request: report the model, the latency and whether JSON mode works."""
    settings = LLMSettings(model=model, base_url=base_url, api_key_env=api_key_env, timeout=timeout,
                           cache=False, max_retries=1, base_delay=0.5)
    secrets = key_secrets(settings)
    try:
        client = build_client(settings)
        t0 = time.perf_counter()
        try:
            reply = uncached(client).complete(PROBE, SamplingParams(max_tokens=PROBE_TOKENS, json_mode=True))
            latency = time.perf_counter() - t0
            models = client.list_models() if hasattr(client, "list_models") else []
            json_flag = getattr(client, "json_supported", None)
        finally:
            client.close()
    except LLMUnavailableError as exc:
        ui.error(console, redact(unavailable_text(exc, base_url or "the OpenAI API"), secrets))
        raise typer.Exit(1) from None
    except LLMError as exc:
        ui.error(console, redact(f"{exc}", secrets))
        raise typer.Exit(1) from None
    _print_check(settings, reply, latency, models, json_flag, secrets)


def _print_check(
    settings: LLMSettings, reply: Any, latency: float, models: list[str], json_flag: bool | None, secrets: tuple[str, ...],
) -> None:
    """The report of ``llmdr llm check``, every line with the key masked."""
    try:
        json.loads(reply.text)
        valid = "valid JSON"
    except json.JSONDecodeError:
        valid = "not valid JSON"
    mode = "supported" if json_flag else ("not supported by the server" if json_flag is False else "unknown")
    where = settings.base_url or ("local file" if settings.model.startswith("gguf:") else "OpenAI")
    lines = [
        f"endpoint   {where}",
        f"model      {settings.model} (answered as {reply.model})",
        f"latency    {latency:.2f} s ({reply.retries} retries)",
        f"JSON mode  {mode}; reply {valid}: {reply.text[:80]!r}",
        f"tokens     {reply.prompt_tokens} prompt, {reply.completion_tokens} completion",
    ]
    if models:
        lines.append(f"models     {', '.join(models[:10])}{' ...' if len(models) > 10 else ''}")
    for line in lines:
        console.print(redact(line, secrets))
    console.print(ui.labelled("ok", "green", ""))


def fake_server(
    port: Annotated[int, typer.Option(help="port on 127.0.0.1")] = 8000,
    mode: Annotated[str | None, typer.Option(help="answer every request with one fault: 500, 429, not-json, html, empty, truncated, no-choices, null-content, hang, echo-auth, echo-auth-error, drop, cut (default: answer as the rule engine)")] = None,
) -> None:
    """Serve a fake OpenAI-compatible endpoint that answers as the rule engine (for dry runs),
    or misbehaves in one way (``--mode``, for fault drills)."""
    from llmdr.llm.fake_server import FakeServer, fault_responder

    try:
        responder = fault_responder(mode) if mode else None
    except ValueError as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    server = FakeServer(responder=responder, port=port)
    console.print(f"fake LLM endpoint at {server.url}{f' answering {mode}' if mode else ''} (Ctrl-C to stop)")
    server.serve_forever()
