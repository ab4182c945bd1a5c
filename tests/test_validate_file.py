"""``llmdr validate`` checks the whole trajectory file.

A real trajectory (the LLMDR loop on a small hand-made instance, three deadlock groups) and
a failed one (the greedy policy alone, stopped at ``max_steps``) are mutated one field at a
time; each mutation must raise its typed error naming the field (and the agent and step
where there is one), through :func:`validate_trajectory` and through the CLI as exactly one
``invalid: ...`` line with exit code 1, never a traceback.
"""

from __future__ import annotations

import copy
import json
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from bench_helpers import ROWS, tiny_sets
from llmdr import Grid, Instance, RunConfig, run_episode
from llmdr.bench import config_from_flags, run_bench
from llmdr.cli import app
from llmdr.errors import (
    IllegalMoveError,
    SolutionError,
    TrajectoryFormatError,
    VertexConflictError,
    WrongResultError,
)
from llmdr.validator import validate_trajectory, validate_trajectory_file

runner = CliRunner()
STARTS = [[5, 5], [0, 6], [4, 0], [4, 3], [2, 0], [2, 6]]
GOALS = [[4, 2], [7, 0], [3, 3], [2, 5], [0, 3], [3, 5]]
FAILED_MAX_STEPS = 24

Doc = dict[str, Any]


def _instance() -> Instance:
    return Instance(Grid.from_rows(ROWS, name="tiny"), np.array(STARTS), np.array(GOALS), max_steps=64, name="tiny")


@pytest.fixture(scope="module")
def solved() -> Doc:
    """The LLMDR loop's trajectory, as read back from JSON: solved, with deadlock groups."""
    doc: Doc = json.loads(json.dumps(run_episode(_instance(), RunConfig("llmdr", "greedy")).trajectory.to_dict()))
    assert doc["success"] and doc["result"]["deadlocks"] >= 2
    assert doc["result"]["involvements"] > doc["result"]["deadlocked_agents"]  # an agent in two groups
    return doc


@pytest.fixture(scope="module")
def failed() -> Doc:
    """The greedy policy alone: stuck, stopped at ``max_steps``."""
    cfg = RunConfig("base", "greedy", max_steps=FAILED_MAX_STEPS)
    doc: Doc = json.loads(json.dumps(run_episode(_instance(), cfg).trajectory.to_dict()))
    assert not doc["success"] and doc["steps"] == FAILED_MAX_STEPS
    return doc


def _set(path: str, value: Any) -> Callable[[Doc], Any]:
    """A mutation setting ``doc[a][b]...`` (``path`` dotted, list indices as numbers) to ``value``."""
    *head, last = [int(k) if k.isdigit() else k for k in path.split(".")]

    def mutate(doc: Doc) -> None:
        target: Any = doc
        for k in head:
            target = target[k]
        target[last] = value(doc) if callable(value) else value

    return mutate


def _delete(path: str) -> Callable[[Doc], None]:
    """A mutation deleting ``doc[a][b]...`` (``path`` as for :func:`_set`)."""
    *head, last = [int(k) if k.isdigit() else k for k in path.split(".")]

    def mutate(doc: Doc) -> None:
        target: Any = doc
        for k in head:
            target = target[k]
        del target[last]

    return mutate


def _jump(doc: Doc) -> None:
    doc["paths"][1][5] = [doc["paths"][1][5][0] + 3, doc["paths"][1][5][1]]


def _collision(doc: Doc) -> tuple[int, int, int]:
    """``(a, b, t)``: agent ``a`` could step onto agent ``b``'s cell at step ``t`` with legal moves."""
    paths = np.array(doc["paths"])
    n, t1, _ = paths.shape
    for t in range(1, t1 - 1):
        for a in range(n):
            for b in range(n):
                near = np.abs(paths[a, [t - 1, t + 1]] - paths[b, t]).sum(axis=1) <= 1
                if a != b and near.all():
                    return a, b, t
    raise AssertionError("no step at which one agent can move onto another")


def _collide(doc: Doc) -> None:
    a, b, t = _collision(doc)
    doc["paths"][a][t] = list(doc["paths"][b][t])


def _collision_message(doc: Doc) -> str:
    a, b, t = _collision(doc)
    return f"paths: agents {sorted((a, b))} share cell {doc['paths'][b][t]} at step {t}"


def _shift_goal(doc: Doc) -> None:
    doc["goals"].append([7, 7])


R = "result."
# (id, which trajectory, mutation, error type, the message's start, a further part of the message)
Text = str | Callable[[Doc], str]
CASES: list[tuple[str, str, Callable[[Doc], Any], type[SolutionError], Text, Callable[[Doc], str]]] = [
    ("format", "solved", _set("format", "llmdr-trajectory/0"), TrajectoryFormatError, "format: 'llmdr-trajectory/0'",
     lambda d: "expected 'llmdr-trajectory/1'"),
    ("no-format", "solved", _delete("format"), TrajectoryFormatError, "format: missing", lambda d: ""),
    ("no-paths", "solved", _delete("paths"), TrajectoryFormatError, "paths: missing", lambda d: ""),
    ("null-success", "solved", _set("success", None), TrajectoryFormatError, "success: null", lambda d: ""),
    ("int-success", "solved", _set("success", 1), TrajectoryFormatError, "success: expected true or false",
     lambda d: "got an integer"),
    ("bool-steps", "solved", _set("steps", True), TrajectoryFormatError, "steps: expected a non-negative integer",
     lambda d: "got a bool"),
    ("float-steps", "solved", _set("steps", 21.0), TrajectoryFormatError, "steps:", lambda d: "got a number"),
    ("str-max-steps", "solved", _set("max_steps", "64"), TrajectoryFormatError, "max_steps:", lambda d: "got a string"),
    ("float-coord", "solved", _set("paths.1.3", lambda d: [d["paths"][1][3][0], 2.0]), TrajectoryFormatError,
     "paths[1][3] (agent 1, step 3): expected [row, col] with two integers", lambda d: ""),
    ("3-coords", "solved", _set("paths.2.4", [1, 2, 3]), TrajectoryFormatError, "paths[2][4] (agent 2, step 4)",
     lambda d: "[1, 2, 3]"),
    ("bool-start", "solved", _set("starts.3", [True, 3]), TrajectoryFormatError, "starts[3] (agent 3)",
     lambda d: "two integers"),
    ("ragged-path", "solved", lambda d: d["paths"][2].pop(), TrajectoryFormatError, "paths[2] (agent 2):",
     lambda d: f"positions, expected steps + 1 = {d['steps'] + 1}"),
    ("missing-path", "solved", lambda d: d["paths"].pop(), TrajectoryFormatError, "paths: 5 paths for 6 agents",
     lambda d: ""),
    ("extra-goal", "solved", _shift_goal, TrajectoryFormatError, "goals: 7 goals for 6 starts", lambda d: ""),
    ("ragged-grid", "solved", _set("grid.1", "..."), TrajectoryFormatError, "grid[1]: 3 cells, row 0 has 8",
     lambda d: ""),
    ("grid-char", "solved", _set("grid.7", "T......."), TrajectoryFormatError, "grid[7]: column 0: 'T'",
     lambda d: "not . or @"),
    ("goal-on-obstacle", "solved", _set("goals.0", [1, 3]), TrajectoryFormatError, "goals[0] (agent 0): [1, 3]",
     lambda d: "on an obstacle"),
    ("shared-goal", "solved", _set("goals.1", [4, 2]), TrajectoryFormatError, "goals[1] (agent 1): [4, 2]",
     lambda d: "also agent 0's"),
    ("jump", "solved", _jump, IllegalMoveError, "paths: agent 1 jumps", lambda d: "at step 5"),
    ("vertex", "solved", _collide, VertexConflictError, _collision_message, lambda d: ""),
    ("success-flipped", "solved", _set("success", False), WrongResultError, "success: reported failure",
     lambda d: f"at step {d['steps']}"),
    ("failure-flipped", "failed", _set("success", True), WrongResultError,
     f"success: reported success at step {FAILED_MAX_STEPS}, but agents [", lambda d: "] are off their goals then"),
    ("steps-over-limit", "solved", _set("max_steps", lambda d: d["steps"] - 1), WrongResultError,
     lambda d: f"steps: {d['steps']} in the file, more than max_steps = {d['steps'] - 1}", lambda d: ""),
    ("failed-early", "failed", _set("max_steps", FAILED_MAX_STEPS + 1), WrongResultError,
     f"steps: a failed run stopped at step {FAILED_MAX_STEPS}, before max_steps = {FAILED_MAX_STEPS + 1}",
     lambda d: ""),
    ("config-limit", "failed", _set("config.max_steps", 30), WrongResultError,
     f"config.max_steps: 30 in the file, max_steps is {FAILED_MAX_STEPS}", lambda d: ""),
    ("config-missing", "solved", _delete("config.plan_length"), TrajectoryFormatError, "config.plan_length: missing",
     lambda d: ""),
    ("config-type", "solved", _set("config.early_replan", "yes"), TrajectoryFormatError,
     "config.early_replan: expected true or false, got a string", lambda d: ""),
    ("config-null-seed", "solved", _set("config.seed", None), TrajectoryFormatError,
     "config.seed: expected an integer, got null", lambda d: ""),
    ("config-unknown", "solved", _set("config.speed", 3), TrajectoryFormatError,
     "config.speed: not a setting of this llmdr version", lambda d: ""),
    ("config-value", "solved", _set("config.method", "magic"), TrajectoryFormatError, "config: method must be one of",
     lambda d: "'magic'"),
    ("result-soc", "solved", _set("result.sum_of_costs", lambda d: d["result"]["sum_of_costs"] + 2), WrongResultError,
     R + "sum_of_costs:", lambda d: f"{d['result']['sum_of_costs'] + 2} in the file, {d['result']['sum_of_costs']} from the paths"),
    ("result-steps", "solved", _set("result.steps", 3), WrongResultError,
     lambda d: f"result.steps: 3 in the file, {d['steps']} from the paths", lambda d: ""),
    ("result-success", "solved", _set("result.success", False), WrongResultError,
     R + "success: false in the file, true from the paths", lambda d: ""),
    ("result-makespan", "solved", _set("result.makespan", None), WrongResultError,
     lambda d: f"result.makespan: null in the file, {d['steps']} from the paths", lambda d: ""),
    ("failed-makespan", "failed", _set("result.makespan", FAILED_MAX_STEPS), WrongResultError,
     R + f"makespan: {FAILED_MAX_STEPS} in the file, null from the paths", lambda d: ""),
    ("result-lb", "solved", _set("result.lower_bound", lambda d: d["result"]["lower_bound"] + 1), WrongResultError,
     R + "lower_bound:", lambda d: f"{d['result']['lower_bound']} from the grid, starts and goals"),
    ("result-isr", "failed", _set("result.isr", 0.5), WrongResultError, R + "isr: 0.5 in the file",
     lambda d: f"{json.dumps(d['result']['isr'])} from the paths"),
    ("result-agents", "solved", _set("result.deadlocked_agents", lambda d: d["result"]["involvements"]),
     WrongResultError, R + "deadlocked_agents:", lambda d: f"{d['result']['deadlocked_agents']} from the events"),
    ("result-involvements", "solved", _set("result.involvements", lambda d: d["result"]["deadlocked_agents"]),
     WrongResultError, R + "involvements:", lambda d: f"{d['result']['involvements']} from the events"),
    ("result-groups", "solved", _set("result.deadlocks", 0), WrongResultError, R + "deadlocks: 0 in the file",
     lambda d: f"{d['result']['deadlocks']} from the events"),
    ("result-agents-count", "solved", _set("result.num_agents", 7), WrongResultError,
     R + "num_agents: 7 in the file, 6 from the paths", lambda d: ""),
    ("result-loops", "solved", _set("result.detection_loops", 1), WrongResultError, R + "detection_loops: 1 in the file",
     lambda d: f"{len(d['events'])} events were recorded"),
    ("result-no-isr", "solved", _delete("result.isr"), TrajectoryFormatError, R + "isr: missing", lambda d: ""),
    ("result-null-soc", "solved", _set("result.sum_of_costs", None), TrajectoryFormatError, R + "sum_of_costs: null",
     lambda d: ""),
    ("result-bool-lb", "solved", _set("result.lower_bound", True), TrajectoryFormatError,
     R + "lower_bound: expected a non-negative integer", lambda d: "got a bool"),
    ("result-list", "solved", _set("result", []), TrajectoryFormatError, "result: expected an object", lambda d: ""),
    ("event-agent", "solved", _set("events.0.groups.0.agent_id", [1, 99]), TrajectoryFormatError,
     "events[0].groups[0].agent_id: agent 99 is not one of the 6 agents", lambda d: f"at step {d['events'][0]['step']}"),
    ("event-not-object", "solved", _set("events.1", 3), TrajectoryFormatError, "events[1]: expected an object",
     lambda d: ""),
    ("event-step", "solved", _set("events.0.step", -1), TrajectoryFormatError, lambda d: f"events[0].step: -1 is outside 0..{d['steps']}",
     lambda d: ""),
    ("event-solution", "solved", _set("events.0.groups.0.solution", "wait"), TrajectoryFormatError,
     "events[0].groups[0].solution: expected leader or radiation", lambda d: "'wait'"),
    ("event-info", "solved", _set("events.0.info", [1]), TrajectoryFormatError, "events[0].info: expected an object",
     lambda d: ""),
    ("event-no-groups", "solved", _delete("events.2.groups"), TrajectoryFormatError, "events[2].groups: missing",
     lambda d: ""),
    ("event-duplicate", "solved", _set("events.0.groups.0.agent_id", [1, 1]), TrajectoryFormatError,
     "events[0].groups[0].agent_id: an agent is listed twice in [1, 1]", lambda d: ""),
]


def _mutated(request: pytest.FixtureRequest, which: str, mutate: Callable[[Doc], Any]) -> tuple[Doc, Doc]:
    original: Doc = request.getfixturevalue(which)
    doc = copy.deepcopy(original)
    mutate(doc)
    return original, doc


def _one_invalid_line(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("invalid: "), output
    assert "Traceback" not in output
    return lines[0].removeprefix("invalid: ")


def test_the_real_trajectories_pass(solved: Doc, failed: Doc, tmp_path: Path) -> None:
    for name, doc in (("solved", solved), ("failed", failed)):
        validate_trajectory(doc)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(doc))
        res = runner.invoke(app, ["validate", str(path)])
        assert res.exit_code == 0 and res.output.startswith(f"valid: 6 agents, {doc['steps']} steps"), res.output


@pytest.mark.parametrize(("which", "mutate", "error", "start", "part"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_mutation_names_its_field(
    request: pytest.FixtureRequest, tmp_path: Path, which: str, mutate: Callable[[Doc], Any],
    error: type[SolutionError], start: Text, part: Callable[[Doc], str],
) -> None:
    original, doc = _mutated(request, which, mutate)
    start = start(original) if callable(start) else start
    with pytest.raises(error) as exc:
        validate_trajectory(doc)
    message = str(exc.value)
    assert type(exc.value) is error and message.startswith(start) and part(original) in message, message
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 1
    assert _one_invalid_line(res.output) == message


def test_conflicts_name_agents_and_step(request: pytest.FixtureRequest) -> None:
    _, doc = _mutated(request, "solved", _jump)
    with pytest.raises(IllegalMoveError) as exc:
        validate_trajectory(doc)
    assert exc.value.agents == (1,) and exc.value.step == 5


@pytest.mark.parametrize(("content", "start"), [
    (b"{not json", "not JSON (line 1, column 2"),
    (b"", "not JSON (line 1, column 1"),
    (b"[1, 2, 3]", "trajectory: expected a JSON object, got a list"),
    (b'"llmdr"', "trajectory: expected a JSON object, got a string"),
    (b"\xff\xfe{}", "not UTF-8 text"),
], ids=["garbage", "empty", "list", "string", "binary"])
def test_files_that_are_no_trajectory(tmp_path: Path, content: bytes, start: str) -> None:
    path = tmp_path / "x.json"
    path.write_bytes(content)
    with pytest.raises(TrajectoryFormatError, match=r"^(\S+: )?" + start.replace("(", r"\(").replace("[", r"\[")):
        validate_trajectory_file(path)
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 1 and start in _one_invalid_line(res.output)


def test_unreadable_paths(tmp_path: Path) -> None:
    for path in (tmp_path / "missing.json", tmp_path):
        res = runner.invoke(app, ["validate", str(path)])
        assert res.exit_code == 1 and "cannot read the file" in _one_invalid_line(res.output)


def test_random_damage_raises_only_typed_errors(solved: Doc) -> None:
    """200 seeded random edits (a field deleted, nulled or replaced by another JSON type): each
    either passes or raises a SolutionError, never another exception."""
    rng = random.Random(0)
    junk: list[Any] = [None, True, 0, -1, 2.5, "x", [], {}, [0], [[0, 0]], {"a": 1}, 10**30]
    raised = 0
    for _ in range(200):
        doc = copy.deepcopy(solved)
        target: Any = doc
        while isinstance(target, (dict, list)) and target and rng.random() < 0.7:
            key = rng.choice(list(target)) if isinstance(target, dict) else rng.randrange(len(target))
            if not isinstance(target[key], (dict, list)) or not target[key]:
                break
            target = target[key]
        if not target or not isinstance(target, (dict, list)):
            continue
        key = rng.choice(list(target)) if isinstance(target, dict) else rng.randrange(len(target))
        if isinstance(target, dict) and rng.random() < 0.2:
            del target[key]
        else:
            target[key] = copy.deepcopy(rng.choice(junk))
        try:
            validate_trajectory(doc)
        except SolutionError:
            raised += 1
    assert raised > 100


def test_a_trajectory_saved_by_the_bench_passes(tmp_path: Path) -> None:
    sets = [str(tiny_sets(tmp_path, count=1)[1])]
    cfg = config_from_flags(sets, "base,base+llmdr(rules)", policy="greedy")
    out = tmp_path / "t.jsonl"
    run_bench(cfg, out, workers=1, trajectory_dir=tmp_path / "traj")
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    episodes = [r for r in rows if r.get("kind") == "episode"]
    assert len(episodes) == 2
    for row in episodes:
        doc = validate_trajectory_file(row["trajectory"])
        assert doc["result"]["isr"] == row["isr"] and doc["result"]["deadlocked_agents"] == row["deadlocked_agents"]
        res = runner.invoke(app, ["validate", row["trajectory"]])
        assert res.exit_code == 0 and res.output.startswith("valid: 6 agents"), res.output
