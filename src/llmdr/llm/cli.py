"""``llmdr llm ...`` (check an endpoint, serve the fake endpoint) and the LLM options of ``llmdr run``.

The options of ``llmdr run`` are declared here (``ModelOpt`` ...) so that ``cli.py`` only
names them; :func:`run_detector` turns them into a detector. Every option left unset
keeps the value of the ``llm:...`` spec, or the default of :class:`LLMSettings`. Before the
first episode it checks the ``--trace`` path and that the endpoint answers, so that a
run against a dead endpoint stops at once with one ``error:`` line.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

from llmdr import ui
from llmdr.llm.detector import LLMDetector
from llmdr.llm.errors import LLMError, LLMUnavailableError
from llmdr.llm.probe import PROBE, PROBE_TOKENS, unavailable_text, uncached
from llmdr.llm.redact import redact
from llmdr.llm.settings import LLMSettings, build_client, build_detector, key_secrets
from llmdr.llm.types import SamplingParams
from llmdr.outputs import check_output_path
from llmdr.ui import make_console

PANEL = "LLM detector (with --detector llm)"

ModelOpt = Annotated[str | None, typer.Option("--model", help="model name, or gguf:PATH for a local GGUF file (default: gpt-4o)", rich_help_panel=PANEL)]
BaseUrlOpt = Annotated[str | None, typer.Option("--base-url", help="OpenAI-compatible endpoint, e.g. http://localhost:8000/v1 (default: OpenAI)", rich_help_panel=PANEL)]
ApiKeyEnvOpt = Annotated[str | None, typer.Option("--api-key-env", help="environment variable holding the API key; default: OPENAI_API_KEY for the OpenAI API only, no key for any other --base-url", rich_help_panel=PANEL)]
PromptOpt = Annotated[str | None, typer.Option("--prompt", help="paper | digest (default: paper)", rich_help_panel=PANEL)]
GateOpt = Annotated[str | None, typer.Option("--gate", help="none | rules: ask only about windows with rule-engine suspects (default: none)", rich_help_panel=PANEL)]
FallbackOpt = Annotated[str | None, typer.Option("--fallback", help="rules | none: who decides when the model cannot (default: rules)", rich_help_panel=PANEL)]
CacheOpt = Annotated[bool | None, typer.Option("--cache/--no-cache", help="on-disk reply cache (default: on)", rich_help_panel=PANEL)]
CacheDirOpt = Annotated[Path | None, typer.Option("--cache-dir", help="reply cache directory (default: $LLMDR_CACHE or ~/.cache/llmdr)", rich_help_panel=PANEL)]
TraceOpt = Annotated[Path | None, typer.Option("--trace", help="JSONL file logging every model call", rich_help_panel=PANEL)]
TimeoutOpt = Annotated[float | None, typer.Option("--llm-timeout", help="seconds per model request (default: 60)", rich_help_panel=PANEL)]
PreflightOpt = Annotated[bool | None, typer.Option("--llm-preflight/--no-llm-preflight", help="check that the endpoint answers before the first episode; --no-llm-preflight runs anyway, the fallback deciding while it is down (default: check)", rich_help_panel=PANEL)]

NO_PREFLIGHT_HINT = "--no-llm-preflight (or --detector llm:preflight=false) runs anyway, the fallback deciding"

app = typer.Typer(help="The LLM deadlock detector: check an endpoint, serve a fake one.", no_args_is_help=True, rich_markup_mode=None)
console = make_console()


def is_llm_spec(detector: str) -> bool:
    """Whether a ``--detector`` value selects the LLM detector (``llm`` or ``llm:...``)."""
    return detector.split(":", 1)[0].strip() == "llm"


def run_detector(detector: str, **options: Any) -> LLMDetector | None:
    """The :class:`~llmdr.llm.detector.LLMDetector` for ``llmdr run``, or ``None`` for other detectors.

    The ``--trace`` path is checked and the endpoint probed (unless ``preflight`` is off)
    before it is returned, so that nothing runs against an endpoint that does not answer.

    Args:
        detector: the ``--detector`` value.
        options: the LLM options of ``llmdr run`` (``None`` = not given).

    Raises:
        ValueError: LLM options without the LLM detector, a bad setting, or a bad ``--trace`` path.
        LLMError: the endpoint does not answer, or rejects the key or the model.
    """
    if not is_llm_spec(detector):
        given = sorted(k for k, v in options.items() if v is not None)
        if given:
            raise ValueError(f"{', '.join('--' + k.replace('_', '-') for k in given)} need --detector llm")
        return None
    overrides = {k: (str(v) if isinstance(v, Path) else v) for k, v in options.items()}
    settings = LLMSettings.from_spec(detector.partition(":")[2], **overrides)
    if settings.trace is not None:
        check_output_path(settings.trace, None, "--trace")
    show_cache_warnings()
    built = build_detector(settings)
    try:
        built.check()
    except LLMUnavailableError as exc:
        built.close()
        raise LLMUnavailableError(f"{exc}; {NO_PREFLIGHT_HINT}", exc.retries, exc.fault, exc.reason) from None
    except LLMError:
        built.close()
        raise
    return built


class _ConsoleWarnings(logging.Handler):
    """Prints the LLM package's warnings (e.g. an unusable reply cache) as ``warning: ...`` lines."""

    def emit(self, record: logging.LogRecord) -> None:
        ui.warning(console, record.getMessage())


_WARNINGS = _ConsoleWarnings(logging.WARNING)


def show_cache_warnings() -> None:
    """Route warnings of ``llmdr.llm`` to the terminal (once; idempotent)."""
    logger = logging.getLogger("llmdr.llm")
    if _WARNINGS not in logger.handlers:
        logger.addHandler(_WARNINGS)


def usage_line(summary: Mapping[str, float]) -> str:
    """One line of what the model calls cost."""
    return (
        f"llm: {int(summary.get('windows', 0))} windows, {int(summary.get('llm_calls', 0))} calls, "
        f"{int(summary.get('cache_hits', 0))} cache hits, {int(summary.get('gated', 0))} skipped by the gate, "
        f"{int(summary.get('prompt_tokens', 0))}+{int(summary.get('completion_tokens', 0))} tokens, "
        f"${summary.get('cost_usd', 0.0):.4f}, {int(summary.get('retries', 0))} retries, "
        f"{int(summary.get('repairs', 0))} repairs, {int(summary.get('fallbacks', 0))} fallbacks "
        f"({int(summary.get('breaker_open', 0))} with the circuit open), "
        f"{summary.get('latency_s', 0.0):.1f} s"
    )


@app.command()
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


@app.command("fake-server")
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
