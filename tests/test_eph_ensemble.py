"""EPH's ensemble (``--policy eph:ensemble=1``): the published member lists, the winner rule, the records, the spec.

The torch tests build a small EPH network with seeded random weights (no shipped weights needed) and
skip without torch like the other architecture tests; the ONNX case also needs onnx.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llmdr import (
    Env,
    Episode,
    GreedyPolicy,
    Policy,
    PolicyError,
    RunConfig,
    make_policy,
    random_instance,
    random_map,
    run_episode,
)
from llmdr.cli import app
from llmdr.errors import SolutionError
from llmdr.learned.eph_ensemble import (
    MOVINGAI_MEMBERS,
    RANDOM_MEMBERS,
    EphEnsemble,
    member_spec,
    pick_winner,
    published_tricks,
    run_ensemble,
    split_ensemble,
)
from llmdr.learned.eph_tricks import EphTricks, eph_tricks_from_options
from llmdr.specs import parse_options
from llmdr.validator import validate_trajectory


def instance():
    """Two agents on a 12x12 map where the members differ: EPH* fails, members succeed in 20 or 32 steps."""
    return random_instance(random_map(12, 12, 0.1, seed=7), 2, seed=7, max_steps=40)


def test_the_published_lists() -> None:
    """configs/eph-sacha.py has 15 members, configs/eph.py 22; the tuples map to our tricks."""
    assert (len(MOVINGAI_MEMBERS), len(RANDOM_MEMBERS)) == (15, 22)
    assert published_tricks(MOVINGAI_MEMBERS[0]) == EphTricks()  # EPH*, the network alone
    assert published_tricks(MOVINGAI_MEMBERS[1]) == EphTricks(tie_break=True)
    assert published_tricks((True, 1, 3, True, 1)) == EphTricks(True, True, 3, "agents", True, "agents")
    assert published_tricks((True, None, 4, True, 3)) == EphTricks(tie_break=True, escape=True, escape_astar="none")
    assert published_tricks(RANDOM_MEMBERS[-1]) == EphTricks(True, True, 5, "none", True, "none")


def test_member_specs_round_trip() -> None:
    """Each member's spec differs from the base spec only in its trick options, and parses back to its tricks."""
    assert member_spec("eph", EphTricks()) == "eph"
    assert member_spec("eph", EphTricks(tie_break=True)) == "eph:tie_break=1"
    for members in (MOVINGAI_MEMBERS, RANDOM_MEMBERS):
        specs = [member_spec("eph:ck.pth,selective=0", published_tricks(m)) for m in members]
        assert len(set(specs)) == len(specs)
        for spec, member in zip(specs, members):
            assert spec.startswith("eph:ck.pth,selective=0")
            options = parse_options(spec.removeprefix("eph:ck.pth,selective=0").lstrip(","))
            assert eph_tricks_from_options(options) == published_tricks(member)


def test_the_winner_rule() -> None:
    """Success first, then the fewest steps, then the first in the list; nobody succeeds: the first member."""
    assert pick_winner([(False, 40), (True, 20), (True, 12), (True, 12)]) == 2
    assert pick_winner([(False, 40), (False, 40), (False, 40)]) == 0
    assert pick_winner([(False, 10), (True, 30)]) == 1


def test_the_ensemble_option_is_split_from_the_rest() -> None:
    assert split_ensemble("ensemble=1") == ("", "movingai")
    assert split_ensemble("ck.pth,ensemble=random,selective=0") == ("ck.pth,selective=0", "random")
    assert split_ensemble("ck.pth,ensemble=0") == ("ck.pth", None)
    assert split_ensemble("ck.pth,full=1") == ("ck.pth,full=1", None)


@pytest.mark.parametrize(("spec", "message"), [
    ("eph:ensemble=1,full=1", r"ensemble=movingai .* cannot be combined with trick options \['full'\]"),
    ("eph:ck.pth,ensemble=1,tie_break=1,hybrid=1", r"trick options \['hybrid', 'tie_break'\]"),
    ("eph:ck.pth,ensemble=2", r"ensemble must be 0, 1 or one of movingai, random, got 2"),
])
def test_ensemble_with_trick_options_or_a_bad_value_is_an_error(spec: str, message: str) -> None:
    with pytest.raises(PolicyError, match=message):
        make_policy(spec)


class _TrickedGreedy(GreedyPolicy):
    """A stand-in EPH policy for the torch-free tests: greedy, with the ``tricks`` an ensemble sets."""

    tricks = EphTricks()


def test_a_member_that_breaks_a_rule_is_refused_and_the_ensemble_is_no_step_policy() -> None:
    ensemble = EphEnsemble(_TrickedGreedy(), "eph")
    inst = instance()

    def tampered(config: RunConfig, member: Policy) -> Episode:
        episode = run_episode(inst, config, member)
        if config.policy == ensemble.specs[3]:
            episode.trajectory.paths[0][1] = list(episode.trajectory.paths[1][1])  # both agents on one cell
        return episode

    with pytest.raises(SolutionError):
        run_ensemble(inst, RunConfig(method="base"), ensemble, tampered)
    with pytest.raises(PolicyError, match="runs whole episodes"):
        ensemble.action_probs(Env(inst))


# -- with an EPH network (torch) --------------------------------------------------------------


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A seeded small EPH network as a torch state dict (``pth``) and, with onnx installed, exported (``onnx``)."""
    torch = pytest.importorskip("torch", reason="needs torch: pip install 'llmdr[train]'", exc_type=ImportError)
    from llmdr.learned.dcc import DccConfig
    from llmdr.learned.eph import EphNet

    torch.manual_seed(0)
    net = EphNet(DccConfig(hidden_dim=16, message_dim=4))
    out = tmp_path_factory.mktemp("eph")
    torch.save(net.state_dict(), out / "eph.pth")
    paths = {"pth": out / "eph.pth"}
    try:
        from llmdr.learned.team_export import export_team_onnx

        paths["onnx"] = export_team_onnx(net, out / "eph.onnx")
    except ImportError:
        pass
    return paths


@pytest.mark.parametrize("fmt", ["pth", "onnx"])
def test_the_winner_is_the_member_the_published_rule_picks(models: dict[str, Path], fmt: str) -> None:
    """Every member as recorded equals that member's spec run alone; the winner's episode is returned."""
    if fmt not in models:
        pytest.skip("needs onnx: pip install 'llmdr[train]'")
    inst, spec = instance(), f"eph:{models[fmt]},ensemble=1"
    episode = run_episode(inst, RunConfig(method="base", policy=spec))
    record = episode.result.extra["ensemble"]
    specs = [member_spec(f"eph:{models[fmt]}", published_tricks(m)) for m in MOVINGAI_MEMBERS]
    assert [m["spec"] for m in record["members"]] == specs
    alone = [run_episode(inst, RunConfig(method="base", policy=s)) for s in specs]  # each built from its own spec
    for e in alone:
        validate_trajectory(e.trajectory.to_dict())
    outcomes = [(e.result.success, e.result.steps) for e in alone]
    assert [(m["success"], m["steps"], m["sum_of_costs"]) for m in record["members"]] == [
        (e.result.success, e.result.steps, e.result.sum_of_costs) for e in alone]
    assert outcomes[0] == (False, 40) and len(set(outcomes)) >= 3  # EPH* fails; the members differ
    best = min((steps, i) for i, (success, steps) in enumerate(outcomes) if success)[1]
    assert record["winner"] == best and record["winner_spec"] == specs[best]
    assert episode.trajectory.paths == alone[best].trajectory.paths
    assert episode.result.wall_time >= sum(m["wall_time"] for m in record["members"])
    assert episode.trajectory.config["policy"] == spec and "ensemble of 15" in episode.result.extra["policy"]["name"]
    validate_trajectory(episode.trajectory.to_dict())
    if fmt == "pth":  # built once and passed in, as ``llmdr bench``'s workers do: the same episode
        again = run_episode(inst, RunConfig(method="base", policy=spec), policy=make_policy(spec))
        assert again.trajectory.paths == episode.trajectory.paths and again.result.extra["policy"]["passed_as_object"]


def test_the_spec_round_trips_through_llmdr_run(models: dict[str, Path], tmp_path: Path) -> None:
    """``llmdr run --method llmdr --policy eph:CKPT,ensemble=1``: the trajectory names the spec and lists the members."""
    (tmp_path / "m.map").write_text("type octile\nheight 4\nwidth 7\nmap\n.......\n.@...@.\n.......\n.......\n")
    spec = f"eph:{models['pth']},ensemble=1"
    out = tmp_path / "t.json"
    res = CliRunner().invoke(app, ["run", "--map", str(tmp_path / "m.map"), "--agents", "2", "--method", "llmdr",
                                   "--max-steps", "24", "--policy", spec, "--out", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    validate_trajectory(doc)
    assert doc["config"]["policy"] == spec and doc["config"]["method"] == "llmdr"
    record = doc["result"]["extra"]["ensemble"]
    assert len(record["members"]) == 15 and record["winner_spec"] == record["members"][record["winner"]]["spec"]
    assert doc["success"] == record["members"][record["winner"]]["success"]
