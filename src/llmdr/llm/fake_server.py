"""A stand-in OpenAI-compatible endpoint on localhost, for tests, benchmarks and dry runs.

A real HTTP server (standard library, one thread per request) speaking
``POST /v1/chat/completions`` and ``GET /v1/models``. It answers from a script of
:class:`Reply` items (valid, fenced or broken JSON, 429 with ``Retry-After``, 500, a
slow reply, a dropped connection, a 200 that is not a completion, a reply cut off midway,
the ``Authorization`` header echoed back) and, once the script is used up, from a responder; the
default responder, :func:`rules_oracle`, reads the window back out of the prompt and
answers as the rule engine would. It counts requests and the most it had open at once.
:data:`FAULTS` names one hostile reply per fault, for a server that always misbehaves.

Run one by hand: ``llmdr llm fake-server --port 8000 [--mode 500]`` (or
``python -m llmdr.llm.fake_server``).
"""

from __future__ import annotations

import argparse
import json
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np

from llmdr.detection import DetectionWindow, RuleDetector


@dataclass(frozen=True)
class Reply:
    """One scripted answer.

    Attributes:
        content: the assistant text of a 200 reply (``None``: ``"content": null``).
        status: the HTTP status; not 200 sends an OpenAI-style error body.
        headers: extra response headers, e.g. ``(("Retry-After", "1"),)``.
        delay_s: wait this long before answering (a client timeout test).
        drop: close the connection without any response.
        raw: send this body instead of a chat completion.
        content_type: the ``Content-Type`` of a ``raw`` body.
        echo_auth: append the request's ``Authorization`` header to the reply text or error message.
        cut: send the headers and half the body, then close the connection.
    """

    content: str | None = "[]"
    status: int = 200
    headers: tuple[tuple[str, str], ...] = ()
    delay_s: float = 0.0
    drop: bool = False
    raw: str | None = None
    content_type: str = "text/html"
    echo_auth: bool = False
    cut: bool = False

    @classmethod
    def ok(cls, content: str) -> Reply:
        return cls(content)

    @classmethod
    def error(cls, status: int, retry_after: str | None = None) -> Reply:
        return cls("", status, (("Retry-After", retry_after),) if retry_after is not None else ())

    @classmethod
    def slow(cls, delay_s: float, content: str = "[]") -> Reply:
        return cls(content, delay_s=delay_s)

    @classmethod
    def dropped(cls) -> Reply:
        return cls("", drop=True)

    @classmethod
    def garbage(cls, body: str = "<html>busy</html>", content_type: str = "text/html") -> Reply:
        """A 200 whose body is not a chat completion."""
        return cls("", raw=body, content_type=content_type)


_JSON = "application/json"
_NULL_CONTENT = json.dumps({
    "id": "chatcmpl-null", "object": "chat.completion", "model": "fake-model",
    "choices": [{"index": 0, "message": {"role": "assistant", "content": None}, "finish_reason": "stop"}],
})
FAULTS: dict[str, Reply] = {
    # one hostile reply per fault, by name (``llmdr llm fake-server --mode NAME``)
    "500": Reply.error(500),
    "429": Reply.error(429, retry_after="1"),
    "not-json": Reply.garbage("Internal error: upstream busy", _JSON),
    "html": Reply.garbage("<html><body><h1>502 Bad Gateway</h1></body></html>"),
    "empty": Reply.garbage("", _JSON),
    "truncated": Reply.garbage('{"id": "chatcmpl-1", "object": "chat.completion", "choices": [{"index": 0, "mess', _JSON),
    "no-choices": Reply.garbage('{"id": "chatcmpl-2", "object": "chat.completion", "choices": []}', _JSON),
    "null-content": Reply.garbage(_NULL_CONTENT, _JSON),
    "hang": Reply.slow(3600.0),
    "echo-auth": Reply("you sent: ", echo_auth=True),
    "echo-auth-error": Reply("", status=400, echo_auth=True),
    "drop": Reply.dropped(),
    "cut": Reply('[{"agent_id": [1], "solution": "leader"}]', cut=True),
}


def fault_responder(mode: str) -> Responder:
    """A responder answering every request with ``FAULTS[mode]``."""
    if mode not in FAULTS:
        raise ValueError(f"unknown fault mode {mode!r}; known: {', '.join(FAULTS)}")
    reply = FAULTS[mode]
    return lambda body: reply


Responder = Callable[[dict[str, Any]], Reply]

PAPER_LINE = re.compile(r"^Agent (\d+), Goal: \[(\d+), (\d+)\], (Step .*)$", re.MULTILINE)
PAPER_STEP = re.compile(r"Position: \[(\d+), (\d+)\], (Arrived|Not arrived)")
DIGEST_LINE = re.compile(
    r"^Agent (\d+): goal \[(\d+), (\d+)\]; cells (.*?); moves .*?distance to goal by step: ([\d, ]+) \(",
    re.MULTILINE,
)
CELL = re.compile(r"\[(\d+), (\d+)\]")


def _user_text(body: dict[str, Any]) -> str:
    """The first user message: the prompt with the window (a repair request comes after it)."""
    return next((str(m.get("content", "")) for m in body.get("messages", []) if m.get("role") == "user"), "")


def window_from_prompt(text: str) -> DetectionWindow | None:
    """The detection window written in a ``paper`` or ``digest`` prompt; ``None`` if there is none.

    The ``paper`` prompt shows no BFS distances: Manhattan distance to goal stands in.
    """
    rows: list[tuple[int, list[int], list[list[int]], list[bool], list[int]]] = []
    for m in DIGEST_LINE.finditer(text):
        cells = [[int(r), int(c)] for r, c in CELL.findall(m.group(4))]
        dist = [int(d) for d in m.group(5).replace(" ", "").split(",") if d]
        rows.append((int(m.group(1)), [int(m.group(2)), int(m.group(3))], cells, [d == 0 for d in dist], dist))
    if not rows:
        for m in PAPER_LINE.finditer(text):
            goal = [int(m.group(2)), int(m.group(3))]
            steps = PAPER_STEP.findall(m.group(4))
            cells = [[int(r), int(c)] for r, c, _ in steps]
            dist = [abs(r - goal[0]) + abs(c - goal[1]) for r, c in cells]
            rows.append((int(m.group(1)), goal, cells, [s == "Arrived" for _, _, s in steps], dist))
    if not rows:
        return None
    return DetectionWindow(
        0,
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[1] for r in rows], dtype=np.int64).reshape(-1, 2),
        np.array([r[2] for r in rows], dtype=np.int64),
        np.array([r[3] for r in rows], dtype=bool),
        np.array([r[4] for r in rows], dtype=np.int64),
    )


def rules_oracle(body: dict[str, Any]) -> Reply:
    """Answer as the rule engine would for the window in the prompt (``{"groups": ...}`` in JSON mode)."""
    window = window_from_prompt(_user_text(body))
    groups = [] if window is None else [g.to_json() for g in RuleDetector().detect(window).groups]
    answer: Any = {"groups": groups} if "response_format" in body else groups
    return Reply.ok(json.dumps(answer))


class FakeServer:
    """The endpoint; use as a context manager. ``url`` is its ``.../v1`` base URL.

    Args:
        script: replies given in order, one per chat request.
        responder: answers once the script is used up (default :func:`rules_oracle`).
        model: the model name it reports.
        reject_json_mode: answer 400 to requests with ``response_format``, as some servers do.
        port: 0 picks a free port.
    """

    def __init__(
        self, script: Sequence[Reply] = (), responder: Responder | None = None, model: str = "fake-model",
        reject_json_mode: bool = False, host: str = "127.0.0.1", port: int = 0,
    ) -> None:
        self.script = list(script)
        self.responder = responder or rules_oracle
        self.model = model
        self.reject_json_mode = reject_json_mode
        self.requests: list[dict[str, Any]] = []
        self.auth_headers: list[str] = []
        self.max_concurrent = 0
        self._in_flight = 0
        self._lock = threading.Lock()
        self._httpd = ThreadingHTTPServer((host, port), _handler_for(self))
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}/v1"

    @property
    def count(self) -> int:
        """Chat requests received."""
        with self._lock:
            return len(self.requests)

    def start(self) -> FakeServer:
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, name="fake-llm-server", daemon=True
        )
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted (for ``llmdr llm fake-server``)."""
        try:
            self._httpd.serve_forever()
        except KeyboardInterrupt:
            pass
        finally:
            self._httpd.server_close()

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()

    def __enter__(self) -> FakeServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def next_reply(self, body: dict[str, Any], auth: str) -> Reply:
        """Record the request and choose its reply."""
        with self._lock:
            self.requests.append(body)
            self.auth_headers.append(auth)
            scripted = self.script.pop(0) if self.script else None
        if self.reject_json_mode and "response_format" in body:
            return Reply.error(400)
        return scripted if scripted is not None else self.responder(body)

    def enter(self) -> None:
        with self._lock:
            self._in_flight += 1
            self.max_concurrent = max(self.max_concurrent, self._in_flight)

    def leave(self) -> None:
        with self._lock:
            self._in_flight -= 1


def completion_body(content: str | None, model: str, prompt_chars: int, n: int) -> dict[str, Any]:
    """An OpenAI ``chat.completion`` object; token counts are characters / 4."""
    prompt_tokens, completion_tokens = max(1, prompt_chars // 4), max(1, len(content or "") // 4)
    return {
        "id": f"chatcmpl-fake-{n}", "object": "chat.completion", "created": int(time.time()), "model": model,
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens,
                  "total_tokens": prompt_tokens + completion_tokens},
    }


class _Handler(BaseHTTPRequestHandler):
    """Serves one :class:`FakeServer` (the ``fake`` class attribute, set by :func:`_handler_for`)."""

    fake: FakeServer

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        return

    def _send(self, status: int, doc: Any, headers: Sequence[tuple[str, str]] = (), cut: bool = False) -> None:
        self._send_bytes(status, json.dumps(doc).encode(), "application/json", headers, cut)

    def _send_text(self, text: str, content_type: str) -> None:
        self._send_bytes(200, text.encode(), content_type)

    def _send_bytes(
        self, status: int, data: bytes, content_type: str, headers: Sequence[tuple[str, str]] = (), cut: bool = False,
    ) -> None:
        """Send a response; ``cut``: announce the whole body, send half, close the connection."""
        self._done()
        try:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(data)))
            for k, v in headers:
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(data[: len(data) // 2] if cut else data)
        except OSError:
            pass  # the client gave up (a timeout test)
        if cut:
            self.wfile.flush()
            self.close_connection = True

    def do_GET(self) -> None:
        if self.path.rstrip("/").endswith("/models"):
            self._send(200, {"object": "list", "data": [{"id": self.fake.model, "object": "model", "owned_by": "llmdr"}]})
        else:
            self._send(404, {"error": {"message": "not found", "type": "not_found"}})

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length") or 0)
        try:
            body = json.loads(self.rfile.read(length) or b"{}")
        except json.JSONDecodeError:
            self._send(400, {"error": {"message": "invalid JSON body", "type": "invalid_request_error"}})
            return
        if not self.path.rstrip("/").endswith("/chat/completions"):
            self._send(404, {"error": {"message": "not found", "type": "not_found"}})
            return
        self.fake.enter()
        self._counted = True
        try:
            self._answer(body)
        finally:
            self._done()

    def _done(self) -> None:
        """Stop counting this request as in flight (before its reply is written, so a
        client that sends its next request as soon as it reads the reply is not
        counted twice)."""
        if getattr(self, "_counted", False):
            self._counted = False
            self.fake.leave()

    def _answer(self, body: dict[str, Any]) -> None:
        auth = self.headers.get("Authorization", "")
        reply = self.fake.next_reply(body, auth)
        time.sleep(reply.delay_s)
        echo = f" {auth}" if reply.echo_auth else ""
        if reply.drop:
            self.close_connection = True
            return
        if reply.raw is not None:
            self._send_text(reply.raw, reply.content_type)
            return
        if reply.status != 200:
            err = {"error": {"message": f"scripted HTTP {reply.status}{echo}", "type": "scripted", "code": None}}
            self._send(reply.status, err, reply.headers)
            return
        content = None if reply.content is None else reply.content + echo
        chars = sum(len(str(m.get("content", ""))) for m in body.get("messages", []))
        self._send(200, completion_body(content, self.fake.model, chars, self.fake.count), reply.headers, reply.cut)


def _handler_for(fake: FakeServer) -> type[BaseHTTPRequestHandler]:
    """A handler class bound to ``fake``."""
    return type("Handler", (_Handler,), {"fake": fake})


def main(argv: Sequence[str] | None = None) -> None:
    """Serve the rule-engine oracle until interrupted."""
    ap = argparse.ArgumentParser(description="A fake OpenAI-compatible endpoint answering as the rule engine.")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--mode", choices=sorted(FAULTS), default=None, help="answer every request with this fault")
    args = ap.parse_args(argv)
    responder = fault_responder(args.mode) if args.mode else None
    server = FakeServer(responder=responder, host=args.host, port=args.port)
    print(f"fake LLM endpoint at {server.url} (Ctrl-C to stop)", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
