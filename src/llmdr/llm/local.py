"""``GgufClient``: a GGUF model file run in-process (``--model gguf:PATH``), the ``llmdr[local]`` extra.

Backends, tried in order: ``xllamacpp`` (prebuilt wheels) and ``llama-cpp-python`` (built
from source). Both take OpenAI-shaped requests, so the reply is read as from a server.
One request runs at a time (a lock); there is no network, so nothing is retried here.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from llmdr.llm.errors import LLMConfigError, LLMError
from llmdr.llm.types import Completion, Message, SamplingParams

GGUF_PREFIX = "gguf:"


def is_gguf(model: str) -> bool:
    """Whether a model name selects a local GGUF file (``gguf:PATH``)."""
    return model.startswith(GGUF_PREFIX)


class _XllamacppBackend:
    def __init__(self, path: Path, n_ctx: int, threads: int) -> None:
        import xllamacpp

        p = xllamacpp.CommonParams()
        p.model.path = str(path)
        p.n_ctx = n_ctx
        p.n_parallel = 1
        p.cpuparams.n_threads = threads
        p.cpuparams_batch.n_threads = threads
        p.warmup = False
        p.verbosity = -1
        self._server = xllamacpp.Server(p)

    def chat(self, request: dict[str, Any]) -> dict[str, Any]:
        try:
            out = self._server.handle_chat_completions(request)
        except ValueError as exc:
            raise LLMError(f"xllamacpp rejected the request: {exc}") from None
        if not isinstance(out, dict):
            raise LLMError(f"xllamacpp returned {type(out).__name__}, not a completion")
        return out

    def close(self) -> None:
        del self._server


class _LlamaCppBackend:
    def __init__(self, path: Path, n_ctx: int, threads: int) -> None:
        import llama_cpp

        self._llm = llama_cpp.Llama(model_path=str(path), n_ctx=n_ctx, n_threads=threads, verbose=False)

    def chat(self, request: dict[str, Any]) -> dict[str, Any]:
        req = dict(request)
        req.pop("model", None)
        try:
            return dict(self._llm.create_chat_completion(**req))
        except ValueError as exc:
            raise LLMError(f"llama-cpp-python rejected the request: {exc}") from None

    def close(self) -> None:
        self._llm.close()


def _load_backend(path: Path, n_ctx: int, threads: int) -> _XllamacppBackend | _LlamaCppBackend:
    for backend in (_XllamacppBackend, _LlamaCppBackend):
        try:
            return backend(path, n_ctx, threads)
        except ImportError:
            continue
    raise LLMConfigError("a gguf: model needs xllamacpp or llama-cpp-python: pip install 'llmdr[local]'")


class GgufClient:
    """An :class:`~llmdr.llm.types.LLMClient` running a GGUF file in this process.

    Args:
        model: ``gguf:PATH`` (or a bare path).
        n_ctx: context size in tokens; prompts of large windows need several thousand.
        threads: CPU threads (0 = all cores).
    """

    def __init__(self, model: str, n_ctx: int = 8192, threads: int = 0) -> None:
        path = Path(model[len(GGUF_PREFIX):] if is_gguf(model) else model).expanduser()
        if not path.is_file():
            raise LLMConfigError(f"GGUF model file {path} does not exist")
        self.model = GGUF_PREFIX + str(path)
        self.path = path
        self._backend = _load_backend(path, n_ctx, threads or os.cpu_count() or 1)
        self._lock = threading.Lock()
        self.json_supported: bool | None = True

    def complete(self, messages: Sequence[Message], params: SamplingParams) -> Completion:
        """Generate one reply; a backend error becomes :class:`LLMError`."""
        req: dict[str, Any] = {
            "messages": [dict(m) for m in messages], "temperature": params.temperature, "max_tokens": params.max_tokens,
        }
        if params.seed is not None:
            req["seed"] = params.seed
        if params.json_mode:
            req["response_format"] = {"type": "json_object"}
        t0 = time.perf_counter()
        with self._lock:
            out = self._backend.chat(req)
        latency = time.perf_counter() - t0
        if "error" in out:
            err = out["error"]
            raise LLMError(f"{self.path.name}: {err.get('message', err) if isinstance(err, dict) else err}")
        choices = out.get("choices") or [{}]
        usage = out.get("usage") or {}
        return Completion(
            text=str((choices[0].get("message") or {}).get("content") or ""),
            model=self.model,
            prompt_tokens=int(usage.get("prompt_tokens", 0)),
            completion_tokens=int(usage.get("completion_tokens", 0)),
            latency_s=latency,
            json_mode=params.json_mode,
        )

    def close(self) -> None:
        """Unload the model."""
        self._backend.close()
