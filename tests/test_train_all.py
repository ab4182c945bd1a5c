"""benchmarks/train_all.py writes its evaluation into a model card's own section, replacing an earlier one."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "train_all.py"


def load_script():
    spec = importlib.util.spec_from_file_location("train_all", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_card_section_is_appended_then_replaced_in_place():
    mod = load_script()
    card = "# Card\n\n## Training\n\nrounds: 2\n\n## Validation\n\n| a |\n"
    once = mod.card_with_section(card, mod.CARD_SECTION, "table one")
    assert once.startswith(card.rstrip("\n")) and once.endswith(f"{mod.CARD_SECTION}\n\ntable one\n")
    twice = mod.card_with_section(once, mod.CARD_SECTION, "table two")
    assert twice.count(mod.CARD_SECTION) == 1 and "table one" not in twice and twice.endswith("table two\n")
    middle = mod.card_with_section(card.replace("## Validation", f"{mod.CARD_SECTION}\n\nold\n\n## Validation"),
                                   mod.CARD_SECTION, "new")
    assert "old" not in middle and middle.index("new") < middle.index("## Validation") and "| a |" in middle


def test_the_evaluation_runs_both_methods_on_paper100():
    args = load_script().bench_args("dcc", Path("results"), 2, 5)
    assert args[args.index("--instances") + 1] == "paper100/*"
    assert args[args.index("--methods") + 1] == "base,base+llmdr(rules)" and args[-2:] == ["--limit", "5"]
