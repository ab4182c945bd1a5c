"""llmdr's own weights for the paper's five architectures ship in the package and run with onnxruntime
alone (no torch): each loads by its plain name, is labelled honestly, has its model card, and drives
an LLMDR episode whose every move is legal."""

from __future__ import annotations

import pytest

from llmdr import RunConfig, make_policy, random_instance, random_map, run_episode, validate_trajectory
from llmdr.learned.team_onnx import shipped_team_path

ARCHS = ("primal", "dhc", "dcc", "sacha", "eph")
LABELS = {"primal": "PRIMAL", "dhc": "DHC", "dcc": "DCC", "sacha": "SACHA", "eph": "EPH*"}


@pytest.mark.parametrize("arch", ARCHS)
def test_the_shipped_weights_load_by_name_and_say_whose_they_are(arch):
    path = shipped_team_path(arch)
    assert path.is_file(), f"{path} is not shipped"
    assert path.stat().st_size < 12 * 2**20  # half precision keeps the package small
    card = path.with_name(f"{arch}_MODEL_CARD.md").read_text()
    assert "These are not the authors' weights" in card
    policy = make_policy(arch)
    assert policy.name == f"{LABELS[arch]} architecture, weights trained by llmdr's imitation learning"


@pytest.mark.parametrize("arch", ARCHS)
def test_each_shipped_model_drives_a_valid_llmdr_episode(arch):
    inst = random_instance(random_map(16, 16, 0.15, seed=0), 10, seed=5, max_steps=48)
    ep = run_episode(inst, RunConfig(method="llmdr", policy=arch))
    validate_trajectory(ep.trajectory.to_dict())
    assert ep.result.extra["decisions"]["policy"] > 0



def test_new_weights_are_new_episodes_and_replace_the_old_rows(tmp_path):
    """A results file resumed after the model file changed runs the episodes again; the report counts
    the new rows only, and says so while a column still mixes two weights files."""
    import shutil

    onnx = pytest.importorskip("onnx", reason="onnx is not installed: pip install -e '.[test]'")
    from bench_helpers import write_set
    from llmdr.bench.config import config_from_dict
    from llmdr.bench.execute import run_bench
    from llmdr.bench.report import summarize
    from llmdr.bench.store import read_results
    from llmdr.registry import policy_fingerprint

    model = tmp_path / "dcc.onnx"
    shutil.copy(shipped_team_path("dcc"), model)
    sets = write_set(tmp_path, "tiny", 4, 2, max_steps=24)
    doc = {"sets": [str(sets)], "policy": f"dcc:{model}", "methods": ["base"]}
    cfg = config_from_dict(doc)
    out = tmp_path / "r.jsonl"
    old = policy_fingerprint(f"dcc:{model}")
    assert run_bench(cfg, out, workers=1).written == 2
    assert run_bench(cfg, out, workers=1).written == 0  # the same weights: resumed, nothing run again
    proto = onnx.load(str(model))
    proto.doc_string = "retrained"  # another file, the same network: a model that changed
    onnx.save(proto, str(model))
    new = policy_fingerprint(f"dcc:{model}")
    assert new != old
    first_cfg = config_from_dict({**doc, "limit": 1})
    assert run_bench(first_cfg, out, workers=1).written == 1
    mixed = read_results(out).episodes
    assert sorted(r["policy_weights"] for r in mixed) == sorted([old, new])
    assert any("2 different weights files" in n for n in summarize(read_results(out)).notes)
    assert run_bench(cfg, out, workers=1).written == 1  # the other episode, with the new weights
    rows = read_results(out).episodes
    assert len(rows) == 2 and {r["policy_weights"] for r in rows} == {new}
    assert not any("weights files" in n for n in summarize(read_results(out)).notes)


def test_shipped_sacha_reads_the_view_scaled_heuristic():
    """llmdr's SACHA weights were trained on the view-scaled heuristic channel; the model says so and the
    policy builds that channel (the published map scale stays the default for the authors' checkpoints)."""
    policy = make_policy("sacha")
    assert policy.inputs.sacha.heuristic_kind == "view"
