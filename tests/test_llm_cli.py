"""``llmdr run --detector llm`` and ``llmdr llm check`` against the localhost endpoint; secrets stay out."""

import json
import sqlite3

from typer.testing import CliRunner

from llm_server import SECRET, FakeServer, Reply
from llmdr import validate_trajectory_file
from llmdr.cli import app

runner = CliRunner()
SMALL = ["--agents", "8", "--seed", "3", "--method", "llmdr"]


def test_run_with_the_llm_detector(tmp_path):
    out = tmp_path / "run.json"
    with FakeServer() as srv:
        res = runner.invoke(app, ["run", "--detector", "llm", "--base-url", srv.url, "--model", "any", *SMALL,
                                  "--cache-dir", str(tmp_path), "--prompt", "digest", "--gate", "rules",
                                  "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "llm:" in res.output and "calls" in res.output
    doc = validate_trajectory_file(out)
    assert doc["config"]["detector"].startswith("llm:model=any,prompt=digest@")
    assert "gate=rules" in doc["config"]["detector"]
    assert doc["result"]["extra"]["detector"]["llm_calls"] == srv.count - 1  # one probe before the episode


def test_spec_options_and_flags_combine(tmp_path):
    with FakeServer() as srv:
        res = runner.invoke(app, ["run", "--detector", "llm:prompt=digest,fallback=none", "--base-url", srv.url,
                                  "--model", "any", "--no-cache", *SMALL, "--out", str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    spec = json.loads((tmp_path / "r.json").read_text())["config"]["detector"]
    assert "prompt=digest@" in spec and "fallback=none" in spec


def test_llm_options_need_the_llm_detector():
    res = runner.invoke(app, ["run", "--model", "gpt-4o", *SMALL])
    assert res.exit_code == 2 and "--model need --detector llm" in res.output


def test_missing_key_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    res = runner.invoke(app, ["run", "--detector", "llm", "--model", "gpt-4o", *SMALL])
    assert res.exit_code == 2 and "OPENAI_API_KEY is not set" in res.output
    assert "Traceback" not in res.output


def test_check_reports_model_latency_and_json():
    with FakeServer(model="served-name") as srv:
        res = runner.invoke(app, ["llm", "check", "--base-url", srv.url, "--model", "any"])
    assert res.exit_code == 0, res.output
    assert "answered as served-name" in res.output and "latency" in res.output
    assert "JSON mode  supported" in res.output and "served-name" in res.output.split("models")[-1]


def test_check_unreachable_endpoint():
    res = runner.invoke(app, ["llm", "check", "--base-url", "http://127.0.0.1:9/v1", "--model", "any", "--timeout", "0.5"])
    assert res.exit_code == 1 and "connection failed" in res.output and "Traceback" not in res.output


def test_the_key_appears_in_no_output(tmp_path, monkeypatch):
    """A recognisable key is sent to the server, and found in no trace, cache, result, log or error."""
    monkeypatch.setenv("LLMDR_SECRET_KEY", SECRET)
    script = [Reply.ok("[]")] + [Reply.error(500)] * 3 + [Reply.ok("not json " + "x" * 10)] * 2 + [Reply.error(418)]
    with FakeServer(script) as srv:  # the probe, then three 500s (the breaker opens), two bad replies, a 418
        res = runner.invoke(app, ["run", "--detector", "llm:max_retries=4,base_delay=0.01,breaker_cooldown=0",
                                  "--base-url", srv.url,
                                  "--model", "any", "--api-key-env", "LLMDR_SECRET_KEY", *SMALL, "--llm-scope", "fleet",
                                  "--cache-dir", str(tmp_path / "cache"), "--trace", str(tmp_path / "trace.jsonl"),
                                  "--out", str(tmp_path / "run.json")])
        auth = set(srv.auth_headers)
        check = runner.invoke(app, ["llm", "check", "--base-url", srv.url, "--model", "any",
                                    "--api-key-env", "LLMDR_SECRET_KEY"])
    assert res.exit_code == 0, res.output
    assert auth == {f"Bearer {SECRET}"}
    trace = (tmp_path / "trace.jsonl").read_text()
    assert '"fallbacks":1' in trace and "HTTP 500" in trace  # errors were written, the key was not
    db = sqlite3.connect(tmp_path / "cache" / "llm-replies.sqlite3")
    cached = json.dumps(db.execute("SELECT * FROM replies").fetchall())
    db.close()
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) >= 3
    for text in [res.output, check.output, cached, *(p.read_bytes().decode("utf-8", "replace") for p in files)]:
        assert SECRET not in text
