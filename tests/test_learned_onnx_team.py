"""Team networks in ONNX: torch/onnxruntime parity for all five architectures, state rollback, no torch at
inference, float16/int8 storage, plain names (``--policy dhc``) and the train -> export -> ship path.

Skipped when torch or onnx is not installed (the core CI job); install ``llmdr[train]`` to run them.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install 'llmdr[train]'", exc_type=ImportError)
pytest.importorskip("onnx", reason="needs onnx: pip install 'llmdr[train]'", exc_type=ImportError)

from llmdr import Env, PolicyError, RunConfig, make_policy, random_instance, random_map, run_episode  # noqa: E402
from llmdr.learned import team_onnx  # noqa: E402
from llmdr.learned.dcc import DCC_ACTIONS, DccConfig, DccNet  # noqa: E402
from llmdr.learned.dhc import DhcConfig, DhcNet  # noqa: E402
from llmdr.learned.eph import EPH_ACTIONS, EPH_FULL, EphNet, EphPolicy  # noqa: E402
from llmdr.learned.primal import PRIMAL_ACTIONS, PrimalConfig, PrimalNet, PrimalPolicy  # noqa: E402
from llmdr.learned.sacha import SACHA_ACTIONS, SachaConfig, SachaNet, SachaPolicy  # noqa: E402
from llmdr.learned.team_export import convert_precision, export_team_onnx  # noqa: E402
from llmdr.learned.team_obs import TEAM_ARCHS  # noqa: E402
from llmdr.learned.team_onnx import action_agreement, honest_name, load_team_onnx  # noqa: E402
from llmdr.learned.torch_policy import TeamPolicy  # noqa: E402
from llmdr.validator import validate_trajectory  # noqa: E402
from policy_helpers import assert_rollback_reproduces  # noqa: E402

ARCHS = ("dhc", "dcc", "primal", "sacha", "sacha0", "eph")


def small(arch: str) -> tuple[torch.nn.Module, object]:
    """A seeded small network of ``arch`` and its original torch policy."""
    torch.manual_seed(3)
    if arch == "dhc":
        net = DhcNet(DhcConfig(cnn_channel=8, hidden_dim=16, comm_dim=8))
        return net, TeamPolicy(net, "dhc")
    if arch == "dcc":
        net = DccNet(DccConfig(hidden_dim=16, message_dim=4))
        return net, TeamPolicy(net, "dcc")
    if arch == "primal":
        net = PrimalNet(PrimalConfig(rnn_size=32, goal_repr=4))
        return net, PrimalPolicy(net)
    if arch.startswith("sacha"):  # sacha: SACHA(C); sacha0: without communication (positions unused), view heuristic
        comm = arch == "sacha"
        net = SachaNet(SachaConfig(hidden_channels=8, hidden_dim=16, communication=comm, heuristic="map" if comm else "view"))
        return net, SachaPolicy(net)
    net = EphNet(DccConfig(hidden_dim=16, message_dim=4))
    return net, EphPolicy(net, EPH_FULL)


def crowded(seed: int = 1, n: int = 12):
    return random_instance(random_map(12, 12, 0.1, seed=seed), n, seed=seed, max_steps=24)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, object]]:
    out = tmp_path_factory.mktemp("team")
    return {arch: (export_team_onnx(small(arch)[0], out / f"{arch}.onnx"), small(arch)[1]) for arch in ARCHS}


def test_action_orders_match_the_networks() -> None:
    orders = {"dcc": DCC_ACTIONS, "primal": PRIMAL_ACTIONS, "sacha": SACHA_ACTIONS, "eph": EPH_ACTIONS}
    for arch, order in orders.items():
        assert TEAM_ARCHS[arch].actions == order


@pytest.mark.parametrize("arch", ARCHS)
def test_onnx_probabilities_equal_the_torch_policy(exported: dict, arch: str) -> None:
    """Same seeded episode, 20 steps of 12 agents (communication in play): probabilities within 1e-4 (EPH with its tricks)."""
    path, reference = exported[arch]
    policy = load_team_onnx(path, tricks=EPH_FULL if arch == "eph" else None)
    inst = crowded()
    env = Env(inst)
    reference.reset(inst)
    policy.reset(inst)
    for _ in range(20):
        want = reference.action_probs(env)
        np.testing.assert_allclose(policy.action_probs(env), want, atol=1e-4)
        env.step(np.argmax(want, axis=1))


@pytest.mark.parametrize("arch", ("dcc", "primal"))
def test_onnx_state_rolls_back_with_the_snapshot(exported: dict, arch: str) -> None:
    policy = load_team_onnx(exported[arch][0])
    inst = crowded(seed=4, n=6)
    assert_rollback_reproduces(policy, inst)


def test_team_onnx_runs_llmdr_without_torch(exported: dict) -> None:
    code = textwrap.dedent(
        f"""
        import sys, importlib.abc
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "torch" or name.startswith("torch."):
                    raise ImportError("torch is blocked in this test")
        sys.meta_path.insert(0, Block())
        from llmdr import RunConfig, make_policy, random_instance, random_map, run_episode
        inst = random_instance(random_map(12, 12, 0.1, seed=2), 6, seed=2, max_steps=24)
        policy = make_policy("eph:{exported['eph'][0]},full=1")
        r = run_episode(inst, RunConfig(method="llmdr", max_steps=24), policy=policy).result
        assert "torch" not in sys.modules
        print("ok", policy.name, r.steps)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok eph:eph.onnx")


def test_spec_with_an_onnx_file_checks_the_architecture(exported: dict) -> None:
    policy = make_policy(f"sacha:{exported['sacha'][0]},memory=0")
    assert policy.name == "sacha:sacha.onnx" and not policy.memory
    with pytest.raises(PolicyError, match="a dhc model, asked for as dcc"):
        make_policy(f"dcc:{exported['dhc'][0]}")
    with pytest.raises(PolicyError, match="unknown primal options"):
        make_policy(f"primal:{exported['primal'][0]},memory=0")
    with pytest.raises(PolicyError, match="expected one of dhc"):
        load_team_onnx(Path(team_onnx.__file__).parent.parent / "data" / "llmdr_local.onnx")


def test_onnx_spec_runs_a_team_model_as_its_architecture(exported: dict) -> None:
    """``onnx:PATH`` reads the file's ``llmdr.arch``: a team model runs as that architecture,
    llmdr's local model stays the local policy."""
    team = make_policy(f"onnx:{exported['dcc'][0]}")
    assert type(team).__name__ == "StepPolicy" and team.name == "dcc:dcc.onnx"
    local = make_policy(f"onnx:{Path(team_onnx.__file__).parent.parent / 'data' / 'llmdr_local.onnx'}")
    assert type(local).__name__ == "OnnxPolicy"


@pytest.mark.parametrize("precision", ["float16", "int8"])
def test_precision_shrinks_the_model_and_keeps_its_actions(exported: dict, tmp_path: Path, precision: str) -> None:
    full = exported["dcc"][0]
    small_path = convert_precision(full, tmp_path / f"dcc.{precision}.onnx", precision)
    assert small_path.stat().st_size < (0.6 if precision == "float16" else 0.4) * full.stat().st_size
    agreement = action_agreement(load_team_onnx(full), load_team_onnx(small_path), [crowded(seed=s) for s in (1, 2)])
    assert agreement >= (0.99 if precision == "float16" else 0.8)


def test_plain_name_names_the_missing_file_and_the_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(team_onnx, "shipped_team_path", lambda arch: tmp_path / f"{arch}.onnx")
    with pytest.raises(PolicyError, match=r"needs a checkpoint.*dcc\.onnx is missing; make it with: llmdr train --arch dcc") as info:
        make_policy("dcc")
    assert str(info.value).endswith(team_onnx.train_command("dcc")) and "--ship" in team_onnx.train_command("dcc")


def test_train_quick_ship_then_plain_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``llmdr train --arch primal --quick --ship``: best.onnx, the card, and ``--policy primal`` runs it, honestly named."""
    from typer.testing import CliRunner

    from llmdr.cli import make_app

    monkeypatch.setattr(team_onnx, "shipped_team_path", lambda arch: tmp_path / "data" / f"{arch}.onnx")
    (tmp_path / "data").mkdir()
    args = ["train", "--arch", "primal", "--quick", "--hidden", "32", "--out", str(tmp_path / "run"), "--no-progress",
            "--time-budget", "5", "--ship"]
    result = CliRunner().invoke(make_app(), args)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "run" / "best.onnx").is_file() and "float16" in result.output
    card = (tmp_path / "data" / "primal_MODEL_CARD.md").read_text()
    assert card.startswith("# PRIMAL architecture, weights trained by llmdr's imitation learning")
    assert "not the authors' weights" in card
    policy = make_policy("primal")
    assert policy.name == honest_name("primal") == "PRIMAL architecture, weights trained by llmdr's imitation learning"
    episode = run_episode(crowded(seed=5, n=4), RunConfig(method="llmdr", max_steps=16), policy=policy)
    validate_trajectory(episode.trajectory.to_dict())
    assert episode.result.extra["policy"]["name"] == policy.name  # the results' policy field
