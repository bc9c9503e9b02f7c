"""One commander per drive without ROS (issue 16): CommanderGate tells the commander's messages
from another
publisher's by their writers' sequence numbers."""

from __future__ import annotations

import numpy as np
import pytest

from catheter_control.drive.supervisor import CommanderGate

A, B = b"gid-a", b"gid-b"


def _gate(first_seq=1, publishers=None):
    gate = CommanderGate("tendon_command")
    gate.graph(publishers if publishers is not None else {A: "/a"})
    assert gate.admit(first_seq) is None
    return gate


@pytest.mark.parametrize("seed", range(20))
def test_the_commanders_messages_are_told_from_anothers_in_any_arrival_order(seed):
    """The commander at 50 (a second of 50 Hz), another from 1: each accepted or refused by its
    stream alone,
    however the two streams interleave (their messages arrive through different writers, in no set
    order)."""
    rng = np.random.default_rng(seed)
    gate = _gate(50)
    gate.graph({A: "/a", B: "/b"})
    a, b = list(range(51, 251)), list(range(1, 201))
    while a or b:  # each stream in its own order, interleaved at random
        stream = a if (a and (not b or rng.random() < 0.5)) else b
        seq = stream.pop(0)
        reason = gate.admit(seq)
        if stream is a:
            assert reason is None, seq
        else:
            assert reason is not None and "/b" in reason and "/a" in reason, (seq, reason)
    assert gate.refused_count == 200 and gate.commander == "/a" and gate.extra == ["/b"]


def test_messages_lost_from_either_stream_are_still_told_apart():
    gate = _gate(100)
    gate.graph({A: "/a", B: "/b"})
    assert gate.admit(3) is not None  # b's stream
    assert gate.admit(130) is None  # a, after 29 lost (the drive fell behind)
    assert gate.admit(40) is not None  # b, after losses too
    assert gate.admit(131) is None


def test_publishers_in_lock_step_are_all_refused():
    """Two streams at the same count cannot be told apart: hold (refuse both) rather than follow
    either."""
    gate = _gate(5)
    gate.graph({A: "/a", B: "/b"})
    assert gate.admit(5) is not None  # b at a's count
    for seq in range(6, 10):
        for _ in range(2):  # both, whichever first
            reason = gate.admit(seq)
            assert reason is not None and "lock-step" in reason


def test_the_next_publisher_takes_over_once_the_commander_left_the_graph():
    gate = _gate(50)
    gate.graph({A: "/a", B: "/b"})
    assert gate.admit(1) is not None
    gate.graph({B: "/b"})  # a left
    assert gate.admit(2) is None and gate.took_over == "/a"
    assert gate.commander == "/b" and gate.extra == []
    assert gate.admit(3) is None and gate.took_over == ""


def test_a_commander_the_graph_lists_late_is_identified_then():
    gate = _gate(1, publishers={})
    assert gate.commander.startswith("unidentified") and gate.doubtful(2)
    gate.graph({A: "/a"})
    assert gate.commander == "/a" and not gate.doubtful(2)


def test_without_sequence_numbers_every_message_is_accepted():
    gate = _gate(7)
    gate.graph({A: "/a", B: "/b"})
    assert gate.admit(None) is None
