"""PRIMAL, SACHA and EPH: published checkpoint layouts, observations, action orders, rollback, EPH's tricks.

Skipped when torch is not installed (the core CI job); install ``llmdr[train]`` to run them.
The TF checkpoint test also needs TensorFlow (``llmdr[tf]``) and is skipped without it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install 'llmdr[train]'", exc_type=ImportError)

from llmdr import Env, Grid, Instance, PolicyError, RunConfig, make_policy, random_instance, random_map, run_episode  # noqa: E402
from llmdr.distances import distance_fields, neighbour_table  # noqa: E402
from llmdr.learned.dcc import DccConfig  # noqa: E402
from llmdr.learned.eph import EPH_FULL, EphNet, EphPolicy, EphTricks, EphWorld, eph_actions, tie_break  # noqa: E402
from llmdr.learned.primal import (  # noqa: E402
    PrimalConfig,
    PrimalNet,
    PrimalObservation,
    PrimalPolicy,
    tf_variable_names,
    torch_state_from_tf,
)
from llmdr.learned.sacha import SachaConfig, SachaNet, SachaObservation, SachaPolicy  # noqa: E402
from llmdr.types import Action  # noqa: E402
from llmdr.validator import validate_trajectory  # noqa: E402
from policy_helpers import assert_rollback_reproduces  # noqa: E402

Layout = dict[str, tuple[int, ...]]


def gru(prefix: str, inp: int, hid: int, gates: int = 3) -> Layout:
    return {f"{prefix}.weight_ih": (gates * hid, inp), f"{prefix}.weight_hh": (gates * hid, hid),
            f"{prefix}.bias_ih": (gates * hid,), f"{prefix}.bias_hh": (gates * hid,)}


def linear(prefix: str, inp: int, out: int, bias: bool = True) -> Layout:
    return {f"{prefix}.weight": (out, inp), **({f"{prefix}.bias": (out,)} if bias else {})}


def conv(prefix: str, inp: int, out: int, k: int) -> Layout:
    return {f"{prefix}.weight": (out, inp, k, k), f"{prefix}.bias": (out,)}


# PRIMAL's ACNet (RNN_SIZE 512, GOAL_REPR_SIZE 12, a 10x10 view), torch names of its variables.
PRIMAL_LAYOUT = {
    **conv("conv1", 4, 128, 3), **conv("conv1a", 128, 128, 3), **conv("conv1b", 128, 128, 3),
    **conv("conv2", 128, 256, 3), **conv("conv2a", 256, 256, 3), **conv("conv2b", 256, 256, 3),
    **conv("conv3", 256, 500, 2), **linear("goal_layer", 3, 12), **linear("h1", 512, 512), **linear("h2", 512, 512),
    **gru("lstm", 512, 512, gates=4), **linear("policy_layer", 512, 5, bias=False),
    **linear("value", 512, 1, bias=False), **linear("blocking", 512, 1, bias=False), **linear("on_goal", 512, 1, bias=False),
}

# SACHA's AttentionPolicy (hidden_channels 128, hidden_dim 256, 2 heads, 9x9 field of view).
SACHA_LAYOUT = {
    **conv("obs_encoder.0", 3, 128, 3),
    **{k: v for i in (2, 3, 4) for c in (1, 2) for k, v in conv(f"obs_encoder.{i}.conv{c}", 128, 128, 3).items()},
    **conv("obs_encoder.5", 128, 16, 1), **gru("memory_encoder", 16 * 81, 256),
    **linear("mha_block.W_Q", 256, 512), **linear("mha_block.W_K", 256, 512), **linear("mha_block.W_V", 256, 512),
    **linear("mha_block.W_O", 512, 256, bias=False),
    "mha_block.mha.in_proj_weight": (1536, 512), "mha_block.mha.in_proj_bias": (1536,),
    **linear("mha_block.mha.out_proj", 512, 512),
    "comm_block.gcn_1.weight": (256, 256), "comm_block.gcn_1.bias": (256,),
    "comm_block.gcn_2.weight": (256, 256), "comm_block.gcn_2.bias": (256,),
    **linear("value_decoder", 256, 1), **linear("advantage_decoder", 256, 5),
}


def _eph_comm(prefix: str) -> Layout:
    return {f"{prefix}.norm1.weight": (256,), f"{prefix}.norm1.bias": (256,),
            f"{prefix}.norm2.weight": (256,), f"{prefix}.norm2.bias": (256,),
            **linear(f"{prefix}.feed_forward.0", 256, 128), **linear(f"{prefix}.feed_forward.2", 128, 256),
            **linear(f"{prefix}.position_embeddings", 81, 16),
            **linear(f"{prefix}.message_key", 272, 128), **linear(f"{prefix}.message_value", 272, 128),
            **linear(f"{prefix}.hidden_query", 256, 128), **linear(f"{prefix}.head_agg", 128, 128),
            **gru(f"{prefix}.gru1", 128, 256), **gru(f"{prefix}.gru2", 256, 256)}


# EPH's Network (hidden_dim 256, CommLayer message_dim 32 x 4 heads, 16-d position embedding).
EPH_LAYOUT = {
    **conv("obs_encoder.0", 6, 64, 3), **conv("obs_encoder.2", 64, 128, 3),
    **conv("obs_encoder.4", 128, 192, 3), **conv("obs_encoder.6", 192, 256, 3),
    **gru("recurrent", 256 + 5, 256), **_eph_comm("comm.request_comm"), **_eph_comm("comm.reply_comm"),
    **linear("adv", 256, 5), **linear("state", 256, 1),
}

LAYOUTS = {"primal": (PRIMAL_LAYOUT, PrimalNet), "sacha": (SACHA_LAYOUT, SachaNet), "eph": (EPH_LAYOUT, EphNet)}


def fake_checkpoint(layout: Layout, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(shape, generator=g) * 0.05 for k, shape in layout.items()}


def small_instance(n: int = 5, seed: int = 0) -> Instance:
    return random_instance(random_map(12, 12, 0.1, seed=seed), n, seed=seed, max_steps=32)


def small_policies() -> list:
    torch.manual_seed(0)
    return [
        PrimalPolicy(PrimalNet(PrimalConfig(rnn_size=32, goal_repr=4))),
        SachaPolicy(SachaNet(SachaConfig(hidden_channels=8, hidden_dim=16, communication=True))),
        EphPolicy(EphNet(DccConfig(hidden_dim=16, message_dim=4))),
        EphPolicy(EphNet(DccConfig(hidden_dim=16, message_dim=4)), EPH_FULL),
    ]


@pytest.mark.parametrize("kind", LAYOUTS)
def test_published_layout_loads_strictly(tmp_path: Path, kind: str) -> None:
    layout, net = LAYOUTS[kind]
    assert {k: tuple(v.shape) for k, v in net().state_dict().items()} == layout
    state = fake_checkpoint(layout)
    saved = {"policy": {"policy": fake_checkpoint(layout, 1), "target_policy": state}, "critic": {}} if kind == "sacha" else state
    torch.save(saved, tmp_path / "ckpt.pth")
    policy = make_policy(f"{kind}:{tmp_path / 'ckpt.pth'}")
    for key, value in state.items():  # SACHA: the target policy, as the published evaluation loads
        torch.testing.assert_close(policy.net.state_dict()[key], value)


@pytest.mark.parametrize("kind", LAYOUTS)
def test_wrong_checkpoints_are_refused_naming_the_key(tmp_path: Path, kind: str) -> None:
    layout = LAYOUTS[kind][0]
    first, last = next(iter(layout)), list(layout)[-1]
    cases = {
        "missing": ({k: v for k, v in fake_checkpoint(layout).items() if k != last}, rf"missing \['{last}'\]"),
        "unexpected": ({**fake_checkpoint(layout), "extra.weight": torch.zeros(2)}, r"unexpected \['extra.weight'\]"),
        "shape": ({**fake_checkpoint(layout), last: torch.zeros(3, 3, 3)}, rf"shape mismatches \['{last}: \(3, 3, 3\)"),
    }
    for name, (state, message) in cases.items():
        torch.save(state, tmp_path / f"{name}.pth")
        with pytest.raises(PolicyError, match=message):
            make_policy(f"{kind}:{tmp_path / name}.pth")
    torch.save({k: v for k, v in fake_checkpoint(layout).items() if k != first}, tmp_path / "other.pth")
    with pytest.raises(PolicyError, match="not a|missing"):
        make_policy(f"{kind}:{tmp_path / 'other.pth'}")


def test_spec_options_are_checked(tmp_path: Path) -> None:
    torch.save(fake_checkpoint(SACHA_LAYOUT), tmp_path / "s.pth")
    assert make_policy(f"sacha:{tmp_path / 's.pth'},comm=1").net.config.communication
    with pytest.raises(PolicyError, match="unknown sacha options"):
        make_policy(f"sacha:{tmp_path / 's.pth'},heads=3")
    torch.save(fake_checkpoint(EPH_LAYOUT), tmp_path / "e.pth")
    assert make_policy(f"eph:{tmp_path / 'e.pth'}").tricks == EphTricks()  # EPH*: no tricks
    assert make_policy(f"eph:{tmp_path / 'e.pth'},full=1").tricks == EPH_FULL
    with pytest.raises(PolicyError, match="hybrid_astar"):
        make_policy(f"eph:{tmp_path / 'e.pth'},hybrid=1,hybrid_astar=some")
    with pytest.raises(PolicyError, match="not found"):
        make_policy(f"primal:{tmp_path / 'missing.pth'}")  # the plain name runs llmdr's own weights


def test_tf_variables_convert_to_the_torch_layout() -> None:
    """TF layouts (HWIO, (in, out), LSTM gates i, j, f, o + forget bias 1) -> torch; the LSTM step agrees."""
    rng = np.random.default_rng(0)
    torch_shapes = {k: tuple(v.shape) for k, v in PrimalNet().state_dict().items()}
    variables = {name: rng.normal(0, 0.05, size=_tf_shape(name)).astype(np.float32) for name in tf_variable_names()}
    state = torch_state_from_tf(variables)
    assert {k: tuple(v.shape) for k, v in state.items()} == torch_shapes
    net = PrimalNet()
    net.load_state_dict(state, strict=True)
    x, h, c = (rng.normal(size=(2, 512)).astype(np.float32) for _ in range(3))
    gates = np.concatenate((x, h), axis=1) @ variables["rnn/basic_lstm_cell/kernel"] + variables["rnn/basic_lstm_cell/bias"]
    i, j, f, o = np.split(gates, 4, axis=1)
    sig = lambda z: 1 / (1 + np.exp(-z))  # noqa: E731
    want_c = c * sig(f + 1.0) + sig(i) * np.tanh(j)
    with torch.no_grad():
        got_h, got_c = net.lstm(torch.from_numpy(x), (torch.from_numpy(h), torch.from_numpy(c)))
    np.testing.assert_allclose(got_c.numpy(), want_c, atol=1e-5)
    np.testing.assert_allclose(got_h.numpy(), np.tanh(want_c) * sig(o), atol=1e-5)
    with pytest.raises(PolicyError, match=r"missing \['Conv/weights'\]"):
        torch_state_from_tf({k: v for k, v in variables.items() if k != "Conv/weights"})


def test_tf_checkpoint_converts(tmp_path: Path) -> None:
    tf = pytest.importorskip("tensorflow", reason="needs TensorFlow: pip install 'llmdr[tf]'", exc_type=ImportError)
    from typer.testing import CliRunner

    from llmdr.cli import make_app

    tf1 = tf.compat.v1
    graph = tf.Graph()
    rng = np.random.default_rng(1)
    with graph.as_default():
        for name in tf_variable_names():
            tf1.get_variable("global/qvalues/" + name, initializer=rng.normal(0, 0.05, size=_tf_shape(name)).astype(np.float32))
        tf1.get_variable("global/qvalues/Conv/weights/Adam", shape=(3, 3, 4, 128))
        saver = tf1.train.Saver()
        with tf1.Session(graph=graph) as sess:
            sess.run(tf1.global_variables_initializer())
            prefix = saver.save(sess, str(tmp_path / "model-1"))
    out = tmp_path / "primal.pth"
    result = CliRunner().invoke(make_app(), ["convert", "primal", prefix, "--out", str(out)])
    assert result.exit_code == 0, result.output
    policy = make_policy(f"primal:{out}")
    reader = tf.train.load_checkpoint(prefix)
    np.testing.assert_allclose(policy.net.h1.weight.detach().numpy(), reader.get_tensor("global/qvalues/fully_connected_1/weights").T)


def _tf_shape(name: str) -> tuple[int, ...]:
    scope, var = name.rsplit("/", 1)
    if scope.startswith("Conv"):
        k = int(scope.split("_")[1]) if "_" in scope else 0
        inp, out = ((4, 128), (128, 128), (128, 128), (128, 256), (256, 256), (256, 256), (256, 500))[k]
        side = 2 if k == 6 else 3
        return (side, side, inp, out) if var == "weights" else (out,)
    if scope.startswith("rnn"):
        return (1024, 2048) if var == "kernel" else (2048,)
    dense = {"fully_connected": (3, 12), "fully_connected_1": (512, 512), "fully_connected_2": (512, 512),
             "fully_connected_3": (512, 5)}.get(scope, (512, 1))
    return dense if var == "weights" else (dense[1],)


def test_forward_shapes_are_batched_over_agents() -> None:
    n = 7
    with torch.no_grad():
        logits, (h, c) = PrimalNet(PrimalConfig(rnn_size=32, goal_repr=4)).team_step(torch.zeros(n, 4, 10, 10), torch.zeros(n, 3), None)
        assert logits.shape == (n, 5) and h.shape == c.shape == (n, 32)
        q, hidden = SachaNet(SachaConfig(hidden_channels=8, hidden_dim=16)).team_step(torch.zeros(n, 3, 3, 9, 9), torch.zeros(n, 2, dtype=torch.long), None)
        assert q.shape == (n, 5) and hidden.shape == (n, 16)
        q, hidden = EphNet(DccConfig(hidden_dim=16, message_dim=4)).team_step(
            torch.zeros(n, 6, 9, 9), torch.zeros(n, 5), torch.arange(2 * n).view(n, 2), None)
        assert q.shape == (n, 5) and hidden.shape == (n, 16)


def test_primal_observation() -> None:
    """Agent 0 at (2, 2), goal (2, 4); agent 1 at (3, 2), goal far away at (0, 30) (drawn at the view edge)."""
    grid = Grid(np.zeros((6, 40), dtype=bool))
    inst = Instance(grid, np.array([[2, 2], [3, 2]]), np.array([[2, 4], [0, 30]]))
    obs = PrimalObservation(10)
    obs.reset(inst)
    view, goal = obs.observe(np.array(inst.starts))
    assert view.shape == (2, 4, 10, 10)
    assert set(zip(*np.nonzero(view[0, 0]))) == {(5, 5), (6, 5)}  # itself and agent 1
    assert list(zip(*np.nonzero(view[0, 1]))) == [(5, 7)]  # own goal
    assert list(zip(*np.nonzero(view[0, 2]))) == [(3, 9)]  # agent 1's goal (0, 30) clamped to the view
    outside = np.ones((10, 10), dtype=bool)
    outside[3:9, 3:] = False  # map rows 0..5, cols 0..7 are in view; the rest lies outside: obstacles
    np.testing.assert_array_equal(view[0, 3], outside)
    np.testing.assert_allclose(goal[0], [0.0, 1.0, 2.0])


def test_sacha_observation_slots() -> None:
    """Slots: the agent itself, then the nearest agents in view; empty slots are zeros."""
    grid = Grid(np.zeros((5, 12), dtype=bool))
    inst = Instance(grid, np.array([[2, 2], [2, 4], [2, 11]]), np.array([[0, 0], [4, 4], [2, 10]]))
    obs = SachaObservation(radius=4, k_obs=3)
    obs.reset(inst)
    slots = obs.observe(np.array(inst.starts))
    assert slots.shape == (3, 3, 3, 9, 9)
    assert list(zip(*np.nonzero(slots[0, 0, 1]))) == [(4, 4)] and list(zip(*np.nonzero(slots[0, 1, 1]))) == [(4, 6)]
    assert not slots[0, 2].any()  # agent 2 is out of agent 0's view
    fields = distance_fields(grid, [(4, 4)])
    assert slots[0, 1, 2, 4, 6] == pytest.approx(fields[0, 2, 4] / 144)  # agent 1's heuristic, seen from agent 0
    assert slots[0, 0, 0, 0, 0] == 1.0 and slots[0, 0, 0, 4, 4] == 0.0  # outside the map is an obstacle


@pytest.mark.parametrize(("net_index", "action"), [("primal", Action.RIGHT), ("sacha", Action.UP), ("eph", Action.STAY)])
def test_action_orders_are_mapped_to_ours(net_index: str, action: Action) -> None:
    """Raise the score of the network's index 1 (PRIMAL: right), 0 (SACHA: up), 4 (EPH: stay)."""
    policy = {"primal": PrimalPolicy(PrimalNet(PrimalConfig(rnn_size=32, goal_repr=4))),
              "sacha": SachaPolicy(SachaNet(SachaConfig(hidden_channels=8, hidden_dim=16))),
              "eph": EphPolicy(EphNet(DccConfig(hidden_dim=16, message_dim=4)))}[net_index]
    with torch.no_grad():
        for p in policy.net.parameters():
            p.zero_()
        if net_index == "primal":
            policy.net.lstm.bias_ih[64:] = 5.0  # g and o gates open: h > 0
            policy.net.policy_layer.weight[1] = 1.0
        elif net_index == "sacha":
            policy.net.advantage_decoder.bias[0] = 5.0
        else:
            policy.net.adv.bias[4] = 5.0
    inst = small_instance()
    policy.reset(inst)
    assert (np.argmax(policy.action_probs(Env(inst)), axis=1) == action).all()


@pytest.mark.parametrize("index", range(4))
def test_memory_rolls_back_with_the_snapshot(index: int) -> None:
    policy = small_policies()[index]
    inst = small_instance(6, seed=4)
    assert_rollback_reproduces(policy, inst)


@pytest.mark.parametrize("index", range(4))
def test_llmdr_episode_with_random_weights_is_valid(index: int) -> None:
    episode = run_episode(small_instance(6, seed=2), RunConfig(method="llmdr", max_steps=24), policy=small_policies()[index])
    validate_trajectory(episode.trajectory.to_dict())
    assert episode.result.steps <= 24


def _world(grid: Grid, goals: np.ndarray) -> EphWorld:
    return EphWorld(neighbour_table(grid), grid.width, goals, distance_fields(grid, [tuple(g) for g in goals.tolist()]))


def test_eph_tie_break_gives_the_cell_to_the_higher_value() -> None:
    """Two agents move onto (0, 1) from both sides; the lower Q-value takes its next best action (stay)."""
    grid = Grid(np.zeros((1, 3), dtype=bool))
    flat = np.array([0, 2])
    q = np.array([[0.5, -9, -9, -9, 2.0], [0.1, -9, -9, 3.0, -9]])  # right for agent 0, left for agent 1
    actions = tie_break(np.argmax(q, axis=1), q.copy(), flat, neighbour_table(grid))
    assert actions.tolist() == [Action.STAY, Action.LEFT]
    q_swap = np.array([[0.0, -9, -9, -9, 2.0], [0.5, -9, -9, 1.0, 0.8]])  # head-on swap between (0, 0) and (0, 1)
    assert tie_break(np.argmax(q_swap, axis=1), q_swap.copy(), np.array([0, 1]), neighbour_table(grid)).tolist() == [Action.RIGHT, Action.RIGHT]


def test_eph_hybrid_guidance_and_escape() -> None:
    """A lone agent follows a shortest path; an agent oscillating over four steps escapes along one."""
    grid = Grid(np.zeros((3, 6), dtype=bool))
    goals = np.array([[0, 5]])
    q = np.array([[1.0, 0, 0, 2.0, 0]])  # the network says left
    world = _world(grid, goals)
    history = np.array([[[0, 1], [0, 2], [0, 1], [0, 2]]])
    positions = np.array([[0, 1]])
    assert eph_actions(q, positions, history, world, EphTricks()).tolist() == [Action.LEFT]
    assert eph_actions(q, positions, history, world, EphTricks(hybrid=True)).tolist() == [Action.RIGHT]
    assert eph_actions(q, positions, history, world, EphTricks(escape=True)).tolist() == [Action.RIGHT]
    steady = np.array([[[0, 1], [0, 1], [0, 1], [0, 2]]])
    assert eph_actions(q, positions, steady, world, EphTricks(escape=True)).tolist() == [Action.LEFT]
