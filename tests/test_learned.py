"""Learned policies without torch: the shipped ONNX model, bring-your-own specs, bad models, state rollback."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from llmdr import (
    Env,
    PolicyError,
    RunConfig,
    make_policy,
    random_instance,
    random_map,
    run_episode,
    validate_trajectory,
)
from llmdr.learned.onnx_policy import OnnxPolicy, shipped_model_path
from llmdr.types import Action
from policy_helpers import assert_rollback_reproduces

onnx = pytest.importorskip("onnx", reason="building test models needs the onnx package (test extra)")
from onnx import TensorProto, helper  # noqa: E402


def linear_model(path: Path, channels: int = 6, side: int = 9, outputs: int = 5, bias: list[float] | None = None,
                 nan: bool = False, meta: dict[str, str] | None = None) -> Path:
    """A tiny ONNX model: flatten, zero weights, a bias; optionally divided by zero (NaN)."""
    feat = channels * side * side
    inits = [
        helper.make_tensor("W", TensorProto.FLOAT, [feat, outputs], np.zeros(feat * outputs, np.float32).tolist()),
        helper.make_tensor("b", TensorProto.FLOAT, [outputs], bias or [0.0] * outputs),
        helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
    ]
    nodes = [helper.make_node("Flatten", ["obs"], ["flat"], axis=1), helper.make_node("MatMul", ["flat", "W"], ["mm"]),
             helper.make_node("Add", ["mm", "b"], ["out" if not nan else "pre"])]
    if nan:
        nodes.append(helper.make_node("Div", ["mm", "zero"], ["out"]))
    graph = helper.make_graph(
        nodes, "test", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", channels, side, side])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["N", outputs])], inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in (meta or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.save(model, str(path))
    return path


def small_instance(n: int = 4, seed: int = 0):
    return random_instance(random_map(12, 12, 0.1, seed=seed), n, seed=seed, max_steps=64)


def test_shipped_model_is_in_the_package() -> None:
    path = shipped_model_path()
    assert path.is_file(), path
    assert path.stat().st_size < 2_000_000
    assert (path.parent / "MODEL_CARD.md").is_file()


def test_shipped_model_loads_and_runs_without_torch() -> None:
    code = textwrap.dedent(
        """
        import sys, importlib.abc
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "torch" or name.startswith("torch."):
                    raise ImportError("torch is blocked in this test")
        sys.meta_path.insert(0, Block())
        from llmdr import RunConfig, make_policy, random_instance, random_map, run_episode
        inst = random_instance(random_map(12, 12, 0.1, seed=0), 4, seed=0, max_steps=64)
        r = run_episode(inst, RunConfig(method="base", policy="learned")).result
        assert "torch" not in sys.modules
        print("ok", r.steps)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok")


def test_learned_policy_alone_shielded_and_with_llmdr() -> None:
    inst = small_instance(6, seed=2)
    for method in ("base", "shield", "llmdr"):
        ep = run_episode(inst, RunConfig(method=method, policy="learned"))
        validate_trajectory(ep.trajectory.to_dict())
        assert ep.result.success or method == "base", method


def test_priority_state_rolls_back_with_the_environment() -> None:
    inst = small_instance(8, seed=3)
    assert_rollback_reproduces(make_policy("learned"), inst, warm=3, steps=5)


def test_missing_model_file() -> None:
    with pytest.raises(PolicyError, match="not found"):
        make_policy("onnx:/no/such/model.onnx")


def test_not_an_onnx_file(tmp_path: Path) -> None:
    bad = tmp_path / "junk.onnx"
    bad.write_text("not a model")
    with pytest.raises(PolicyError, match="cannot load ONNX model"):
        OnnxPolicy(bad)


def test_wrong_input_shape_is_reported_at_load(tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match="channels 6"):
        OnnxPolicy(linear_model(tmp_path / "m.onnx", channels=7))
    meta = {"llmdr.channels": "agents,obstacles", "llmdr.radius": "4"}
    with pytest.raises(PolicyError, match="channels 2"):
        OnnxPolicy(linear_model(tmp_path / "m2.onnx", channels=6, meta=meta))


def test_wrong_output_shape_is_reported_at_load(tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match=r"expected \(N, 5\)"):
        OnnxPolicy(linear_model(tmp_path / "m.onnx", outputs=4))


def test_nan_output_is_reported_at_the_step(tmp_path: Path) -> None:
    policy = OnnxPolicy(linear_model(tmp_path / "nan.onnx", nan=True))
    with pytest.raises(PolicyError, match="step 0: output is NaN"):
        run_episode(small_instance(), RunConfig(method="base"), policy=policy)


def test_user_model_without_metadata_reads_the_dhc_layout(tmp_path: Path) -> None:
    policy = OnnxPolicy(linear_model(tmp_path / "m.onnx", side=7, bias=[0, 0, 0, 0, 5]))
    assert policy.spec.radius == 3 and len(policy.spec.channels) == 6
    inst = small_instance()
    policy.reset(inst)
    assert (np.argmax(policy.action_probs(Env(inst)), axis=1) == Action.RIGHT).all()


def test_output_order_and_probabilities_from_metadata(tmp_path: Path) -> None:
    meta = {"llmdr.actions": "up,down,left,right,stay", "llmdr.output": "probs"}
    policy = OnnxPolicy(linear_model(tmp_path / "m.onnx", bias=[0.1, 0.1, 0.1, 0.1, 0.6], meta=meta))
    inst = small_instance()
    policy.reset(inst)
    probs = policy.action_probs(Env(inst))
    np.testing.assert_allclose(probs[0], [0.6, 0.1, 0.1, 0.1, 0.1])


def test_python_factory_spec(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "my_policies.py").write_text(
        "from llmdr import GreedyPolicy\n"
        "def make():\n    return GreedyPolicy()\n"
        "def broken():\n    return 42\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert make_policy("python:my_policies:make").name == "greedy"
    with pytest.raises(PolicyError, match="does not implement Policy"):
        make_policy("python:my_policies:broken")
    with pytest.raises(PolicyError, match="cannot load"):
        make_policy("python:my_policies:nothing")
    with pytest.raises(PolicyError, match="MODULE:FACTORY"):
        make_policy("python:justone")


def test_a_missing_checkpoint_is_named() -> None:
    # the plain name runs llmdr's own weights (tests/test_shipped_archs.py); a checkpoint path must exist
    import importlib.util

    expected = "checkpoint not found: /nonexistent/dhc.pth" if importlib.util.find_spec("torch") else "need torch"
    with pytest.raises(PolicyError, match=expected):
        make_policy("dhc:/nonexistent/dhc.pth")


def test_sampling_temperature_comes_from_the_model_and_is_reproducible() -> None:
    inst = small_instance(6, seed=5)
    sampled, mode = make_policy("learned"), make_policy("learned:temperature=0")
    assert sampled.temperature == 0.5 and mode.temperature == 0.0  # the shipped model records 0.5
    env = Env(inst)
    for p in (sampled, mode):
        p.reset(inst)
    a, b = sampled.action_probs(env), sampled.action_probs(env)
    np.testing.assert_array_equal(a, b)  # a pure function of (seed, step): look-ahead and replay agree
    raw = mode.action_probs(env)
    assert not np.allclose(a, raw)
    np.testing.assert_allclose(raw.sum(axis=1), 1.0)
    with pytest.raises(PolicyError, match="temperature"):
        make_policy("learned:temperature=-1")


def test_the_previous_weights_ship_beside_the_default_by_name() -> None:
    from llmdr.registry import policy_fingerprint

    ordered, default = make_policy("learned:weights=ordered"), make_policy("learned")
    assert ordered.temperature == 1.0 and default.temperature == 0.5  # each model's own metadata
    assert policy_fingerprint("learned:weights=ordered") != policy_fingerprint("learned")
    assert (shipped_model_path("ordered").with_name("llmdr_local_ordered_MODEL_CARD.md")).is_file()
    inst = small_instance(6, seed=5)
    ep = run_episode(inst, RunConfig(method="llmdr", policy="learned:weights=ordered", detector="rules"))
    assert ep.result.success and ep.trajectory.config["policy"].startswith("learned:weights=ordered")
    with pytest.raises(PolicyError, match="weights must be one of default, ordered"):
        make_policy("learned:weights=newest")
