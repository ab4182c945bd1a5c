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
