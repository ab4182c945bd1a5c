"""Settings and specs, the factory hook, prices, the gate, and no openai import at ``import llmdr``."""

import subprocess
import sys

import numpy as np
import pytest

from llm_server import FakeServer
from llmdr import RuleDetector, make_detector
from llmdr.detection import DetectionWindow
from llmdr.llm import DIGEST, PAPER, LLMDetector, LLMSettings, PriceTable, RuleGate, load_prices


def test_spec_records_prompt_version_and_round_trips():
    s = LLMSettings(model="gpt-4o-mini", prompt="digest", gate="rules", temperature=0.2)
    spec = s.spec()
    assert spec.startswith(
        f"llm:model=gpt-4o-mini,prompt={DIGEST.version},gate=rules,scope=neighbourhood,fallback=rules,temperature=0.2")
    back = LLMSettings.from_spec(spec.partition(":")[2])
    assert back.spec() == spec and back.prompt == "digest"


def test_a_changed_prompt_is_refused():
    with pytest.raises(ValueError, match="current 'paper' template is"):
        LLMSettings.from_spec("prompt=paper@00000000")


@pytest.mark.parametrize("arg, message", [
    ("colour=blue", "unknown llm detector settings"), ("prompt=haiku", "prompt must be one of"),
    ("gate=always", "gate must be one of"), ("scope=map", "scope must be one of"), ("fallback=guess", "fallback must be one of"),
    ("cache=maybe", "cache must be true or false"), ("timeout=-1", "timeout must be positive"),
    ("max_retries=x", "max_retries must be a number"),
])
def test_bad_settings_name_the_value(arg, message):
    with pytest.raises(ValueError, match=message):
        LLMSettings.from_spec(arg)


def test_values_are_coerced():
    s = LLMSettings.from_spec("model=7,cache=off,json_mode=1,seed=none,base_url=http://h:1/v1,timeout=5")
    assert (s.model, s.cache, s.json_mode, s.seed, s.base_url, s.timeout) == ("7", False, True, None, "http://h:1/v1", 5.0)


def test_factory_builds_the_llm_detector(tmp_path):
    with FakeServer() as srv:
        det = make_detector(f"llm:model=m,base_url={srv.url},cache_dir={tmp_path},prompt=digest")
        assert isinstance(det, LLMDetector) and det.prompt is DIGEST and det.spec.startswith("llm:model=m,prompt=digest@")
        det.close()


def test_import_llmdr_does_not_import_openai():
    code = "import sys, llmdr, llmdr.registry, llmdr.llm, llmdr.cli; print('openai' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_prices():
    table = PriceTable()
    assert table.cost("gpt-4o-mini-2024-07-18", 1_000_000, 0) == pytest.approx(0.15)
    assert table.cost("gpt-4o", 1000, 1000) == pytest.approx((1000 * 2.5 + 1000 * 10) / 1e6)
    assert table.cost("gguf:/m.gguf", 10**6, 10**6) == 0.0 and table.cost("my-local-model", 5, 5) == 0.0


def test_prices_from_a_file(tmp_path):
    p = tmp_path / "prices.json"
    p.write_text('{"my-model": [1.0, 2.0], "gpt-4o": [0, 0]}')
    table = load_prices(p)
    assert table.cost("my-model", 10**6, 10**6) == 3.0 and table.cost("gpt-4o", 10**6, 0) == 0.0
    p.write_text('{"m": [1]}')
    with pytest.raises(ValueError, match="must be \\[input, output\\]"):
        load_prices(p)


def _window() -> DetectionWindow:
    """Agents 0 and 1 stuck side by side; 2 arrived next to them; 3 moving far away; 4 arrived far away."""
    still = lambda r, c: [[r, c]] * 3  # noqa: E731
    pos = np.array([still(0, 0), still(0, 1), still(1, 1), [[5, 0], [5, 1], [5, 2]], still(9, 9)])
    arrived = np.array([[False] * 3, [False] * 3, [True] * 3, [False] * 3, [True] * 3])
    dist = np.array([[4] * 3, [4] * 3, [0] * 3, [6, 5, 4], [0] * 3])
    goals = np.array([[0, 4], [0, 5], [1, 1], [5, 6], [9, 9]])
    return DetectionWindow(0, np.arange(5), goals, pos, arrived, dist)


def test_rule_gate_keeps_suspects_and_neighbours_only():
    w = _window()
    sent = RuleGate().select(w)
    assert sent.agent_ids.tolist() == [0, 1, 2]
    assert RuleDetector().detect(sent).groups == RuleDetector().detect(w).groups
    quiet = w.subset([3, 4])
    assert RuleGate().select(quiet).num_candidates == 0


def test_paper_is_the_default_prompt():
    assert LLMSettings().prompt == "paper" and PAPER.name == "paper"
