"""Provenance: the code's digest covers what decides an episode, and a results file resumed after the code
changed runs its episodes again, its report saying so while a column mixes two versions."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench_helpers import write_set
from llmdr.bench import config_from_dict, read_results, run_bench
from llmdr.bench import tasks as bench_tasks
from llmdr.bench.report import summarize
from llmdr.provenance import code_fingerprint, source_digest, source_files


def _tree(root: Path) -> None:
    for rel, text in {"env.py": "STEP = 1\n", "_ext.c": "int f(void);\n", "cli/run.py": "HELP = 'run'\n",
                      "bench/report.py": "TITLE = 'x'\n", "data/card.md": "# card\n"}.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


def test_the_digest_follows_the_code_that_decides_episodes(tmp_path: Path) -> None:
    _tree(tmp_path)
    assert [p.relative_to(tmp_path).as_posix() for p in source_files(tmp_path)] == ["_ext.c", "env.py"]
    first = source_digest(tmp_path)
    (tmp_path / "cli/run.py").write_text("HELP = 'run an episode'\n")  # presentation only
    (tmp_path / "bench/report.py").write_text("TITLE = 'y'\n")
    (tmp_path / "data/card.md").write_text("# another card\n")
    assert source_digest(tmp_path) == first
    (tmp_path / "env.py").write_text("STEP = 2\n")
    assert source_digest(tmp_path) != first
    (tmp_path / "env.py").write_text("STEP = 1\n")
    assert source_digest(tmp_path) == first  # contents, not times
    (tmp_path / "env.py").rename(tmp_path / "grid.py")
    assert source_digest(tmp_path) != first  # names too


def test_the_installed_package_has_a_digest_and_every_row_carries_it(tmp_path: Path) -> None:
    assert len(code_fingerprint()) == 12 and int(code_fingerprint(), 16) >= 0
    sets = write_set(tmp_path, "tiny", 3, 1, max_steps=24)
    out = tmp_path / "r.jsonl"
    run_bench(config_from_dict({"sets": [str(sets)], "methods": ["pibt"]}), out, workers=1)
    results = read_results(out)
    assert results.header["code"] == code_fingerprint()
    (row,) = results.episodes
    assert row["code"] == code_fingerprint() and row["key"].endswith(f"|c={code_fingerprint()}")


def test_new_code_is_new_episodes_and_replaces_the_old_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sets = write_set(tmp_path, "tiny", 3, 2, max_steps=24)
    doc = {"sets": [str(sets)], "methods": ["pibt", "base"], "policy": "greedy"}
    cfg = config_from_dict(doc)
    out = tmp_path / "r.jsonl"
    old = code_fingerprint()
    assert run_bench(cfg, out, workers=1).written == 4
    assert run_bench(cfg, out, workers=1).written == 0  # the same code: resumed, nothing run again
    new = "0123456789ab"
    monkeypatch.setattr(bench_tasks, "code_fingerprint", lambda: new)  # what the next version's digest would be
    assert run_bench(config_from_dict({**doc, "limit": 1}), out, workers=1).written == 2
    mixed = read_results(out).episodes
    assert len(mixed) == 4 and sorted(r["code"] for r in mixed) == sorted([old, old, new, new])
    notes = summarize(read_results(out)).notes
    assert sum("2 different versions of llmdr's code" in n for n in notes) == 2  # one per column
    assert run_bench(cfg, out, workers=1).written == 2  # the other instance, with the new code
    rows = read_results(out).episodes
    assert len(rows) == 4 and {r["code"] for r in rows} == {new}
    assert not any("versions of llmdr's code" in n for n in summarize(read_results(out)).notes)
