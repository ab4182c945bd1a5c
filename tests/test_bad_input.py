"""Bad input is one clear, typed error: malformed instance sets, impossible agent counts, broken policies."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from llmdr import (
    Grid,
    Instance,
    InstanceError,
    PolicyError,
    RunConfig,
    load_instance_set,
    make_instance,
    make_policy,
    random_instance,
    random_map,
    read_scen,
    run_episode,
)
from llmdr.instance import default_max_steps, lower_bound

ROWS = ["....", "....", "...."]
GOOD = {"starts": [[0, 0], [2, 3]], "goals": [[2, 0], [0, 3]], "grid": ROWS}


def write_set(tmp_path: Path, doc: object) -> Path:
    path = tmp_path / "set.json"
    path.write_text(json.dumps(doc))
    return path


def a_set(*instances: object, **top: object) -> dict[str, object]:
    return {"name": "t", "num_agents": 2, "max_steps": 32, "instances": list(instances), **top}


def test_a_well_formed_set_loads(tmp_path: Path) -> None:
    s = load_instance_set(write_set(tmp_path, a_set(GOOD, GOOD)))
    assert len(s) == 2 and s.instances[1].starts.tolist() == [[0, 0], [2, 3]] and s.max_steps == 32


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ([GOOD], r"expected a JSON object, got list of 1 items"),
        ({"num_agents": 2, "instances": [GOOD]}, r"missing key 'max_steps'"),
        (a_set(GOOD, num_agents="2"), r"'num_agents' must be a positive integer, got str '2'"),
        (a_set(GOOD, max_steps=0), r"'max_steps' must be a positive integer, got int 0"),
        (a_set(), r"'instances' must be a non-empty list, got list of 0 items"),
        ({"num_agents": 2, "max_steps": 9, "instances": {"0": GOOD}}, r"'instances' must be a non-empty list, got dict"),
        (a_set(GOOD, map=3), r"'map' must be a map name, got int 3"),
    ],
)
def test_bad_set_documents_name_the_file(tmp_path: Path, doc: object, message: str) -> None:
    path = write_set(tmp_path, doc)
    with pytest.raises(InstanceError, match=rf"^{path}: {message}"):
        load_instance_set(path)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"goals": GOOD["goals"], "grid": ROWS}, r"missing key 'starts'"),
        ({"starts": GOOD["starts"], "grid": ROWS}, r"missing key 'goals'"),
        ("start", r"expected an object with 'starts' and 'goals', got str 'start'"),
        ({**GOOD, "starts": []}, r"'starts': expected a non-empty list of \[row, col\] pairs, got list of 0 items"),
        ({**GOOD, "starts": [[0, 0], [2]]}, r"'starts': agent 1: expected a \[row, col\] pair, got \[2\]"),
        ({**GOOD, "goals": [[2, 0], [0, 3, 1]]}, r"'goals': agent 1: expected a \[row, col\] pair, got \[0, 3, 1\]"),
        ({**GOOD, "starts": [[0, 0], [2, 1.5]]}, r"'starts': agent 1: coordinates must be integers, got \[2, 1.5\]"),
        ({**GOOD, "starts": [[0, 0], [2, "3"]]}, r"'starts': agent 1: coordinates must be integers, got \[2, '3'\]"),
        ({**GOOD, "goals": [[True, 0], [0, 3]]}, r"'goals': agent 0: coordinates must be integers, got \[True, 0\]"),
        ({**GOOD, "starts": [0, 0, 2, 3]}, r"'starts': agent 0: expected a \[row, col\] pair, got 0"),
        ({**GOOD, "grid": "...."}, r"'grid' must be a non-empty list of row strings, got str"),
        ({"starts": GOOD["starts"], "goals": GOOD["goals"]}, r"has no 'grid' and the set names no 'map'"),
        ({**GOOD, "starts": [[0, 0]], "goals": [[2, 0]]}, r"has 1 agents, the set says 2"),
    ],
)
def test_bad_instances_name_the_file_and_index(tmp_path: Path, bad: object, message: str) -> None:
    path = write_set(tmp_path, a_set(GOOD, bad))
    with pytest.raises(InstanceError, match=rf"^{path} instance 1: {message}"):
        load_instance_set(path)


def test_invalid_json_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "set.json"
    path.write_text('{"num_agents": 2,\n "max_steps": }')
    with pytest.raises(InstanceError, match=rf"^{path}, line 2: invalid JSON"):
        load_instance_set(path)


@pytest.mark.parametrize(
    ("starts", "message"),
    [
        ([0, 0, 2, 3], r"expected a list of \[row, col\] pairs, got shape \(4,\)"),
        ([[0, 0, 1], [2, 3, 1]], r"got shape \(2, 3\)"),
        ([[0, 0], [2.5, 3]], r"coordinates must be integers, got 2.5"),
        ([[0, 0], [2, 3]], None),
    ],
)
def test_instances_are_never_reshaped_or_truncated(starts: object, message: str | None) -> None:
    grid = Grid.from_rows(ROWS)
    if message is None:  # whole floats are exact: accepted
        assert Instance(grid, np.array(starts, dtype=float), np.array(GOOD["goals"])).starts.dtype == np.int64
        return
    with pytest.raises(InstanceError, match=message):
        make_instance(grid, starts, GOOD["goals"], name="t")


def test_an_instance_needs_agents(tmp_path: Path) -> None:
    with pytest.raises(InstanceError, match="t: the instance has no agents"):
        make_instance(Grid.from_rows(ROWS), [], [], name="t")
    scen = tmp_path / "empty.scen"
    scen.write_text("version 1\n")
    with pytest.raises(InstanceError, match=rf"^{scen}: the scenario has no agents"):
        read_scen(scen, Grid.from_rows(ROWS))
    with pytest.raises(InstanceError, match="number of agents must be >= 1, got 0"):
        read_scen(scen, Grid.from_rows(ROWS), num_agents=0)


@pytest.mark.parametrize("n", [0, -1])
def test_random_instance_needs_at_least_one_agent(n: int) -> None:
    with pytest.raises(InstanceError, match=f"number of agents must be >= 1, got {n}"):
        random_instance(Grid.from_rows(ROWS), n)


def test_too_many_agents_fail_before_any_work() -> None:
    grid = random_map(400, 400, 0.2, seed=0)
    t0 = time.perf_counter()
    with pytest.raises(InstanceError, match=r"200000 agents but only \d+ free cells"):
        random_instance(grid, 200_000)
    assert time.perf_counter() - t0 < 0.5


def test_default_step_limit_scales_with_the_map_and_the_bound() -> None:
    big = random_instance(Grid.from_rows(["." * 256] * 256), 2, seed=0)
    assert big.max_steps == max(1024, 2 * lower_bound(big)) == default_max_steps(big.grid, lower_bound(big))
    assert random_instance(Grid.from_rows(ROWS), 2, seed=0).max_steps == 256
    assert random_instance(Grid.from_rows(ROWS), 2, seed=0, max_steps=9).max_steps == 9
    maze = ["." * 40] + ["@" * 39 + ".", "." * 40, "." + "@" * 39, "." * 40] * 15  # a long zig-zag corridor
    far = make_instance(Grid.from_rows(maze), [[0, 0]], [[60, 0]])
    assert lower_bound(far) > 2 * (61 + 40) and far.max_steps == 2 * lower_bound(far)


def test_a_step_limit_below_the_lower_bound_warns() -> None:
    inst = make_instance(Grid.from_rows(["......"]), [[0, 0]], [[0, 5]], max_steps=64, name="line")
    with pytest.warns(UserWarning, match="line: the makespan lower bound 5 exceeds max_steps 3"):
        ep = run_episode(inst, RunConfig("base", "greedy", max_steps=3))
    assert not ep.result.success and ep.result.steps == 3


# -- policies ------------------------------------------------------------------------------

POLICIES = '''
import numpy as np
from llmdr import GreedyPolicy

class Fixed(GreedyPolicy):
    def __init__(self, make):
        super().__init__()
        self.name = "fixed"
        self.make = make
    def action_probs(self, env):
        return self.make(env.num_agents)

def wrong_shape():
    return Fixed(lambda n: np.full((n, 4), 0.25))
def nan():
    return Fixed(lambda n: np.full((n, 5), np.nan))
def negative():
    return Fixed(lambda n: np.tile([1.2, -0.2, 0.0, 0.0, 0.0], (n, 1)))
def unnormalised():
    return Fixed(lambda n: np.full((n, 5), 0.5))
def not_numbers():
    return Fixed(lambda n: "up")
def raises_in_step():
    return Fixed(lambda n: 1 / 0)
def raises():
    raise RuntimeError("no weights here")
'''


@pytest.fixture
def broken_policies(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "broken_policies.py").write_text(POLICIES)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "python:broken_policies"


@pytest.mark.parametrize(
    ("factory", "message"),
    [
        ("wrong_shape", r"policy 'fixed': step 0: output has shape \(2, 4\), expected \(2, 5\)"),
        ("nan", r"policy 'fixed': step 0: NaN or infinite probabilities for agents \[0, 1\]"),
        ("negative", r"policy 'fixed': step 0: negative probabilities for agents \[0, 1\]"),
        ("unnormalised", r"policy 'fixed': step 0: probabilities that do not sum to 1 for agents \[0, 1\]"),
        ("not_numbers", r"policy 'fixed': step 0: output is not a numeric array \(str: "),
        ("raises_in_step", r"policy 'fixed': step 0: ZeroDivisionError: division by zero"),
        ("raises", r"python:broken_policies:raises: the factory raised RuntimeError: no weights here"),
    ],
)
@pytest.mark.parametrize("method", ["base", "shield", "llmdr"])
def test_a_broken_policy_is_a_policy_error_at_the_first_step(broken_policies: str, factory: str, message: str, method: str) -> None:
    inst = make_instance(Grid.from_rows(ROWS), GOOD["starts"], GOOD["goals"])
    with pytest.raises(PolicyError, match=message):
        run_episode(inst, RunConfig(method, f"{broken_policies}:{factory}"))


def test_a_failing_option_names_the_spec() -> None:
    with pytest.raises(PolicyError, match=r"cannot build policy 'greedy:noise=2': ValueError: noise must be in \[0, 1\], got 2"):
        make_policy("greedy:noise=2")
    with pytest.raises(PolicyError, match=r"cannot build policy 'greedy:speed=2': TypeError"):
        make_policy("greedy:speed=2")


onnx = pytest.importorskip("onnx", reason="building test models needs the onnx package (test extra)")
from onnx import TensorProto, helper  # noqa: E402


def bias_model(path: Path, bias: list[float], meta: dict[str, str], pool: bool = False) -> Path:
    """An ONNX model (6 channels, radius 4) whose every row is ``bias``; ``pool``: one row for the whole team."""
    feat = 6 * 9 * 9
    inits = [helper.make_tensor("W", TensorProto.FLOAT, [feat, 5], [0.0] * (feat * 5)),
             helper.make_tensor("b", TensorProto.FLOAT, [5], bias)]
    nodes = [helper.make_node("Flatten", ["obs"], ["flat"], axis=1), helper.make_node("MatMul", ["flat", "W"], ["mm"]),
             helper.make_node("Add", ["mm", "b"], ["pre" if pool else "out"])]
    if pool:
        nodes.append(helper.make_node("ReduceMean", ["pre"], ["out"], axes=[0], keepdims=1))
    graph = helper.make_graph(nodes, "bias", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", 6, 9, 9])],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["M", 5])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize(
    ("bias", "meta", "pool", "message"),
    [
        ([0.0] * 5, {}, True, r"m: step 0: output has shape \(1, 5\), expected \(2, 5\)"),
        ([1.0, -0.5, 0.0, 0.0, 0.5], {"llmdr.output": "probs"}, False, r"m: step 0: 'probs' output has negative or all-zero rows"),
    ],
)
def test_a_bad_onnx_output_is_a_policy_error_at_the_first_step(tmp_path: Path, bias: list[float], meta: dict[str, str],
                                                               pool: bool, message: str) -> None:
    model = bias_model(tmp_path / "m.onnx", bias, meta, pool)
    inst = make_instance(Grid.from_rows(ROWS), GOOD["starts"], GOOD["goals"])
    with pytest.raises(PolicyError, match=message):
        run_episode(inst, RunConfig("base", f"onnx:{model}"))


def test_an_unreachable_goal_in_a_set_names_the_instance_agent_and_cells(tmp_path: Path) -> None:
    """Validation compares connected regions (no distance field): a wall cuts agent 1 off its goal."""
    walled = {"starts": [[0, 0], [2, 3]], "goals": [[2, 0], [0, 0]], "grid": ["..@.", "..@.", "..@."]}
    path = write_set(tmp_path, a_set({**GOOD, "goals": [[2, 1], [0, 3]]}, walled))
    with pytest.raises(InstanceError, match=r"set\.json instance 1: agent 1: goal \[0, 0\] is unreachable from start \[2, 3\]"):
        load_instance_set(path)
