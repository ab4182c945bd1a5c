"""Torch-side learned models: DHC/DCC checkpoint layouts, ONNX export parity, training smoke run, recurrent rollback.

Skipped when torch is not installed (the core CI job); install ``llmdr[train]`` to run them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install 'llmdr[train]'", exc_type=ImportError)

from llmdr import Env, PolicyError, RunConfig, make_policy, random_instance, random_map, run_episode  # noqa: E402
from llmdr.learned.dcc import DccConfig, DccNet  # noqa: E402
from llmdr.learned.dhc import DhcConfig, DhcNet  # noqa: E402
from llmdr.learned.torch_policy import TeamPolicy, load_torch_policy  # noqa: E402
from llmdr.types import Action  # noqa: E402
from policy_helpers import assert_rollback_reproduces  # noqa: E402


def gru(prefix: str, inp: int, hid: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.weight_ih": (3 * hid, inp), f"{prefix}.weight_hh": (3 * hid, hid),
            f"{prefix}.bias_ih": (3 * hid,), f"{prefix}.bias_hh": (3 * hid,)}


def linear(prefix: str, inp: int, out: int, bias: bool = True) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.weight": (out, inp), **({f"{prefix}.bias": (out,)} if bias else {})}


def conv(prefix: str, inp: int, out: int, k: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.weight": (out, inp, k, k), f"{prefix}.bias": (out,)}


# The published DHC model.py (cnn_channel 128, hidden_dim 256, 2 heads of 64).
DHC_LAYOUT = {
    **conv("obs_encoder.0", 6, 128, 3),
    **{k: v for i in (2, 3, 4) for b in (1, 2) for k, v in conv(f"obs_encoder.{i}.block{b}", 128, 128, 3).items()},
    **conv("obs_encoder.5", 128, 16, 1),
    **gru("recurrent", 16 * 7 * 7, 256),
    **linear("comm.self_attn.W_Q", 256, 128), **linear("comm.self_attn.W_K", 256, 128), **linear("comm.self_attn.W_V", 256, 128),
    **linear("comm.self_attn.W_O", 128, 64, bias=False),
    **gru("comm.update_cell", 64, 256),
    **linear("adv", 256, 5), **linear("state", 256, 1),
}


def _dcc_comm(prefix: str) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.norm.weight": (256,), f"{prefix}.norm.bias": (256,), **linear(f"{prefix}.position_embeddings", 81, 16),
            **linear(f"{prefix}.message_key", 272, 128), **linear(f"{prefix}.message_value", 272, 128),
            **linear(f"{prefix}.hidden_query", 256, 128), **linear(f"{prefix}.head_agg", 128, 128), **gru(f"{prefix}.update", 128, 256)}


# The published DCC model.py (hidden_dim 256, 4 heads of 32, 16-d position embedding).
DCC_LAYOUT = {
    **conv("obs_encoder.0", 6, 64, 3), **conv("obs_encoder.2", 64, 128, 3),
    **conv("obs_encoder.4", 128, 192, 3), **conv("obs_encoder.6", 192, 256, 3),
    **gru("recurrent", 256 + 5, 256),
    **_dcc_comm("comm.request_comm"), **_dcc_comm("comm.reply_comm"),
    **linear("adv", 256, 5), **linear("state", 256, 1),
}


def fake_checkpoint(layout: dict[str, tuple[int, ...]], seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(shape, generator=g) * 0.05 for k, shape in layout.items()}


def small_instance(n: int = 5, seed: int = 0):
    return random_instance(random_map(12, 12, 0.1, seed=seed), n, seed=seed, max_steps=32)


@pytest.mark.parametrize(("kind", "layout", "net"), [("dhc", DHC_LAYOUT, DhcNet), ("dcc", DCC_LAYOUT, DccNet)])
def test_published_layout_loads_strictly(tmp_path: Path, kind: str, layout: dict, net: type) -> None:
    own = {k: tuple(v.shape) for k, v in net().state_dict().items()}
    assert own == layout
    state = fake_checkpoint(layout)
    for i, saved in enumerate([state, (state, 1000), {"module." + k: v for k, v in state.items()}]):
        path = tmp_path / f"{kind}{i}.pth"
        torch.save(saved, path)
        policy = make_policy(f"{kind}:{path}")
        for key, value in state.items():
            torch.testing.assert_close(policy.net.state_dict()[key], value)


def test_wrong_checkpoint_names_the_keys(tmp_path: Path) -> None:
    state = fake_checkpoint(DHC_LAYOUT)
    state["adv.weight"] = torch.zeros(4, 256)
    state.pop("state.bias")
    torch.save(state, tmp_path / "bad.pth")
    with pytest.raises(PolicyError, match=r"missing \['state.bias'\].*adv.weight"):
        load_torch_policy("dhc", tmp_path / "bad.pth")
    torch.save(fake_checkpoint(DHC_LAYOUT), tmp_path / "dhc.pth")
    with pytest.raises(PolicyError, match="not a DCC checkpoint"):
        load_torch_policy("dcc", tmp_path / "dhc.pth")
    with pytest.raises(PolicyError, match="not found"):
        load_torch_policy("dcc", tmp_path / "none.pth")


def test_dcc_action_order_is_mapped_to_ours() -> None:
    net = DccNet(DccConfig(selective=False))
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.adv.bias[4] = 5.0  # DCC index 4 is stay
    policy = TeamPolicy(net, "dcc")
    inst = small_instance()
    policy.reset(inst)
    assert (np.argmax(policy.action_probs(Env(inst)), axis=1) == Action.STAY).all()
    with torch.no_grad():
        net.adv.bias.zero_()
        net.adv.bias[0] = 5.0  # DCC index 0 is up
    policy.reset(inst)
    assert (np.argmax(policy.action_probs(Env(inst)), axis=1) == Action.UP).all()


@pytest.mark.parametrize("net", [DhcNet(DhcConfig(cnn_channel=8, hidden_dim=16, comm_dim=8)), DccNet(DccConfig(hidden_dim=16, message_dim=4))])
def test_recurrent_state_rolls_back_with_the_snapshot(net: torch.nn.Module) -> None:
    torch.manual_seed(0)
    policy = TeamPolicy(net, "small")
    inst = small_instance(6, seed=4)
    assert_rollback_reproduces(policy, inst)
    assert run_episode(inst, RunConfig(method="llmdr", max_steps=20), policy=policy).result.steps <= 20


def test_onnx_and_torch_agree(tmp_path: Path) -> None:
    pytest.importorskip("onnx")
    from llmdr.learned.export import export_onnx
    from llmdr.learned.local_net import LocalNet, LocalNetConfig
    from llmdr.learned.onnx_policy import OnnxPolicy
    from llmdr.observations import CHANNELS, ObservationSpec

    torch.manual_seed(1)
    spec = ObservationSpec(4, CHANNELS)
    model = LocalNet(LocalNetConfig(len(CHANNELS)))
    policy = OnnxPolicy(export_onnx(model, spec, tmp_path / "m.onnx"))
    assert policy.spec == spec
    obs = np.random.default_rng(0).uniform(-1, 1, size=(37, *spec.shape)).astype(np.float32)
    with torch.no_grad():
        want = model(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(policy.backend(obs), want, rtol=1e-4, atol=1e-5)


def test_training_smoke_run_lowers_the_loss_and_exports(tmp_path: Path) -> None:
    pytest.importorskip("onnx")
    from llmdr.learned.onnx_policy import OnnxPolicy
    from llmdr.learned.training import Trainer, quick_config

    history = Trainer(quick_config(time_budget=2.0, epochs=4), tmp_path, progress=False, log=lambda s: None).run()
    assert history[-1]["loss"] < history[0]["first_loss"]
    policy = OnnxPolicy(tmp_path / "best.onnx")
    run_episode(small_instance(), RunConfig(method="base"), policy=policy)
    resumed = Trainer(quick_config(time_budget=2.0, epochs=4, rounds=len(history) + 1), tmp_path, progress=False,
                      log=lambda s: None).run(resume=True)
    assert [e["round"] for e in resumed] == list(range(len(history) + 1))


@pytest.mark.parametrize(("arch", "expert"), [("dhc", "pibt"), ("dcc", "pibt"), ("primal", "pibt"), ("sacha", "pibt"), ("eph", "lacam")])
def test_team_networks_train_with_the_same_pipeline(tmp_path: Path, arch: str, expert: str) -> None:
    """Imitation lowers the loss; the state dict loads strictly as ``ARCH:best.pth``; a resumed run reads the
    stored team episodes back (inputs, labels, states at chunk starts) and goes on with the next round."""
    from llmdr.learned.training import Trainer, quick_config

    sizes = {"hidden": 32} if arch == "primal" else {"width": 8, "hidden": 16}
    config = quick_config(arch=arch, expert=expert, epochs=3, rounds=1, time_budget=5.0, **sizes)
    history = Trainer(config, tmp_path, progress=False, log=lambda s: None).run()
    assert history[-1]["loss"] < history[0]["first_loss"]
    policy = make_policy(f"{arch}:{tmp_path / 'best.pth'}")  # the published key layout, loaded strictly
    run_episode(small_instance(), RunConfig(method="base"), policy=policy)
    if arch == "sacha":
        resumed = Trainer(quick_config(arch=arch, epochs=1, rounds=2, time_budget=5.0, **sizes), tmp_path, progress=False,
                          log=lambda s: None)
        assert [e["round"] for e in resumed.run(resume=True)] == [0, 1]
        assert resumed.learner.size(resumed.shards[0]) == history[0]["new_samples"]
