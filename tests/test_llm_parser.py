"""The reply parser: where it finds the JSON, what it accepts, how it fails."""

import pytest

from llmdr import DeadlockGroup, Strategy
from llmdr.llm import ReplyParseError, parse_groups

IDS = [1, 2, 3, 5]
ONE = (DeadlockGroup((1, 2), Strategy.LEADER),)


@pytest.mark.parametrize("reply", [
    '[{"agent_id": [2, 1], "solution": "leader"}]',
    '```json\n[{"agent_id": [1, 2], "solution": "leader"}]\n```',
    '```\n{"groups": [{"agent_id": [1, 2], "solution": "leader"}]}\n```',
    'Agents 1 and 2 are stuck at [0, 3]. Answer: [{"agent_id": [1, 2], "solution": "LEADER"}] Hope this helps.',
    'Here is the group: {"agent_id": [1, 2], "solution": "leader"}',
    '{"groups": [{"agent_ids": [1, 2], "solution": " leader "}]}',
], ids=["bare", "fenced", "fenced-object", "prose", "single-object", "groups-key"])
def test_accepted_forms(reply):
    assert parse_groups(reply, IDS) == ONE


def test_no_deadlock_forms():
    assert parse_groups("[]", IDS) == ()
    assert parse_groups('{"groups": []}', IDS) == ()
    assert parse_groups("No deadlock here: []", IDS) == ()


def test_several_groups_keep_their_solutions():
    reply = '[{"agent_id": [3], "solution": "leader"}, {"agent_id": [5, 1], "solution": "radiation"}]'
    assert parse_groups(reply, IDS) == (DeadlockGroup((3,), Strategy.LEADER), DeadlockGroup((1, 5), Strategy.RADIATION))


@pytest.mark.parametrize("reply, message", [
    ("I could not decide.", "no complete JSON"),
    ('[{"agent_id": [1, 2], "solution": "leader"}', "no complete JSON"),
    ('{"groups": [{"agent_id": [1], "solution": "leader"}', "no complete JSON"),
    ('[{"agent_id": [1, 9], "solution": "leader"}]', "[9] are not among"),
    ('[{"agent_id": [1, 1], "solution": "leader"}]', "[1] appear more than once"),
    ('[{"agent_id": [1], "solution": "leader"}, {"agent_id": [1, 2], "solution": "radiation"}]', "[1] appear more than once"),
    ('[{"agent_id": [1], "solution": "swap"}]', 'must be "leader" or "radiation"'),
    ('[{"agent_id": [], "solution": "leader"}]', "non-empty list"),
    ('[{"agent_id": [true], "solution": "leader"}]', "not an integer"),
    ("[1, 2]", "must be an object"),
    ('{"answer": 3}', "expected a list of groups"),
], ids=["prose", "truncated-list", "truncated-object", "unknown-id", "duplicate", "two-groups", "bad-solution",
        "empty-group", "bool-id", "bare-ids", "other-object"])
def test_failures_carry_the_reply(reply, message):
    with pytest.raises(ReplyParseError) as info:
        parse_groups(reply, IDS)
    assert message in str(info.value)
    assert info.value.reply == reply
    assert isinstance(info.value, ValueError)
