"""The README is current: every generated block matches what the code produces, and its Python
example runs as written (``benchmarks/readme.py --check``; ``--write`` regenerates)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "readme.py"
sys.path.insert(0, str(SCRIPT.parent))

pytest.importorskip("PIL", reason="the README check renders the figure: pip install -e '.[test]'")
pytest.importorskip("onnx", reason="the README check counts the model's parameters: pip install -e '.[test]'")
import readme  # noqa: E402

DATA_FREE = ["default-run", "figure", "model-size", "prompt-spec", "render-timings", "local-model", "facts"]
"""Blocks that need no benchmark data (the figure's pixels are checked with ``figure``)."""


def _check(only: list[str], data: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, **({"LLMDR_DATA": str(data)} if data else {})}
    return subprocess.run([sys.executable, str(SCRIPT), "--check", "--only", *only], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_blocks_without_data_are_current():
    proc = _check(DATA_FREE)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "up to date" in proc.stdout


def test_detector_benchmark_blocks_are_current(data_dir: Path):
    proc = _check(["agreement", "gate-share"], data_dir)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_python_example_runs_as_written():
    examples = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert examples, "the README has no ```python example"
    if not (ROOT.parent / "shared" / "benchmarks" / "maps").is_dir():
        pytest.skip("the README's example reads ../shared/benchmarks: no shared/ next to this checkout")
    for code in examples:
        if "from pogema" in code:
            continue  # the POGEMA example needs the extra: tests/test_pogema.py runs it in its venv
        proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert re.fullmatch(r"(True|False) \d+\n", proc.stdout), proc.stdout


def test_a_stale_block_fails_with_a_diff_naming_it():
    text = (ROOT / "README.md").read_text()
    body = readme.find_blocks(text)["prompt-spec"].body
    stale = readme.replace_bodies(text, {"prompt-spec": body.replace("@", "@0000")})
    problems = readme.check_blocks(stale, readme.Sources(), only=["prompt-spec"])
    assert len(problems) == 1
    assert "block 'prompt-spec' is out of date" in problems[0]
    assert "--- README.md [prompt-spec]" in problems[0] and "+++ regenerated [prompt-spec]" in problems[0]


def test_markers_fail_loudly():
    good = "a <!-- generated: x (cmd) -->1<!-- end generated --> b <!-- measured: y -->2<!-- end measured -->"
    blocks = readme.find_blocks(good)
    assert {n: (b.kind, b.body) for n, b in blocks.items()} == {"x": ("generated", "1"), "y": ("measured", "2")}
    assert readme.replace_bodies(good, {"x": "3"}) == good.replace("-->1<", "-->3<")
    with pytest.raises(readme.ReadmeError, match="no end marker"):
        readme.find_blocks("<!-- generated: x -->1")
    with pytest.raises(readme.ReadmeError, match="an end marker is missing"):
        readme.find_blocks("<!-- generated: x -->1 <!-- generated: y -->2<!-- end generated -->")
    with pytest.raises(readme.ReadmeError, match="appears twice"):
        readme.find_blocks(good + good)


def test_unlabelled_measured_block_and_unknown_block_are_reported():
    text = "<!-- measured: render-timings -->0.5 s<!-- end measured --><!-- generated: nope -->1<!-- end generated -->"
    problems = readme.check_blocks(text, readme.Sources(), only=["render-timings"])
    assert problems == ["unknown block 'nope' in the README",
                        "measured block 'render-timings' does not say when it was measured ('measured on ')"]


TABLE = """\
          demo
┏━━━━━━━━┳━━━━━┳━━━━━━┓
┃ method ┃  EL ┃    s ┃
┡━━━━━━━━╇━━━━━╇━━━━━━┩
│ greedy │ 512 │ 0.49 │
└────────┴─────┴──────┘
  EL: episode length; s: seconds
"""


def test_timing_column_is_cut_out_of_the_table():
    assert readme.drop_columns(TABLE) == (
        "      demo\n"
        "┏━━━━━━━━┳━━━━━┓\n"
        "┃ method ┃  EL ┃\n"
        "┡━━━━━━━━╇━━━━━┩\n"
        "│ greedy │ 512 │\n"
        "└────────┴─────┘\n"
        "  EL: episode\n"
        "   length; s:\n"
        "    seconds"
    )
    assert readme.table_cells(TABLE) == {"greedy": {"method": "greedy", "EL": "512", "s": "0.49"}}


def test_pixel_comparison(tmp_path: Path):
    from PIL import Image

    a, b, c = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "c.png"
    Image.new("RGB", (4, 3), (1, 2, 3)).save(a)
    Image.new("RGB", (4, 3), (1, 2, 3)).save(b, optimize=True)
    img = Image.new("RGB", (4, 3), (1, 2, 3))
    img.putpixel((3, 2), (1, 2, 4))
    img.save(c)
    assert readme.same_pixels(a, b)
    assert not readme.same_pixels(a, c)


def test_a_default_stated_in_the_prose_is_checked():
    text = " ".join((ROOT / "README.md").read_text().split())
    assert readme.check_facts(text) == []
    fact = next(f for f in readme._facts() if "block_cost" in f.phrase)
    said = fact.phrase.format(fact.value())
    assert readme.check_facts(text.replace(said, fact.phrase.format(999))) == [
        f"the README no longer says {said!r} (the code's value): update the sentence, or this fact in benchmarks/readme.py"
    ]


def test_the_solvers_block_is_labelled_with_the_day_its_results_file_ran(data_dir: Path, tmp_path: Path):
    out = tmp_path / "solvers.json"
    run = [sys.executable, str(SCRIPT.parent / "solvers.py"), "--limit", "1", "--methods", "lacam", "--sets",
           "random32_32agents", "--data", str(data_dir), "--out", str(out)]
    assert subprocess.run(run, cwd=ROOT, capture_output=True, text=True, timeout=300).returncode == 0
    os.utime(out, (0, 86400 * 365 * 20))  # as if written on 1989-12-27
    args = readme.argparse.Namespace(results=str(out), data=None, workers=1)
    block = readme.measure_solvers(args)
    assert "Measured on 1989-12-2" in block and "printed from `solvers.json`, written by an earlier run" in block
    assert "random32_32agents | lacam" in block
    with pytest.raises(readme.ReadmeError, match="no such file"):
        readme.measure_solvers(readme.argparse.Namespace(results=str(tmp_path / "none.json"), data=None, workers=1))
