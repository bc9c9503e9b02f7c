"""CatheterClient.using: the commander's method and feedback for a block, the previous values after
it."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.parameter import Parameter

from catheter_control.control.commander import CommandMethod
from catheter_control.control.feedback import FeedbackMode
from catheter_control.ros.client import CatheterClient
from catheter_control.ros.interface import DEFAULT_NAMESPACE

from ros_helpers import TENDONS, RosHarness


@pytest.fixture
def commander():
    """configuration_command's method and feedback parameters (a stand-in node) and a client."""
    h = RosHarness()
    node = h.add(
        rclpy.create_node("configuration_command", namespace=DEFAULT_NAMESPACE, context=h.context)
    )
    node.declare_parameter(
        "method", "min_norm"
    )  # not the default: restored is what was, not a constant
    node.declare_parameter("feedback", "configuration")
    client = CatheterClient(context=h.context, executor=h.executor, tendon_names=TENDONS)
    yield node, client
    client.close()
    h.close()


def _values(node) -> tuple[str, str]:
    return node.get_parameter("method").value, node.get_parameter("feedback").value


def test_using_sets_both_and_restores_the_previous_values(commander):
    node, client = commander
    with client.using(method=CommandMethod.CONSTRAINED, feedback=FeedbackMode.NONE) as same:
        assert same is client
        assert _values(node) == ("constrained", "none")
        client.set_feedback(FeedbackMode.TIP)  # the block may switch the loop itself
    assert _values(node) == ("min_norm", "configuration")


def test_using_restores_on_an_exception_and_leaves_what_it_was_not_given(commander):
    node, client = commander
    with pytest.raises(KeyError):
        with client.using(method="geometric"):
            assert _values(node) == ("geometric", "configuration")
            node.set_parameters([Parameter("feedback", value="tip")])
            raise KeyError("inside")
    assert _values(node) == (
        "min_norm",
        "tip",
    )  # feedback was not the block's: left as the block left it


def test_str_enums_are_the_parameter_strings():
    assert CommandMethod("weighted_pinv") is CommandMethod.WEIGHTED_PINV
    assert "constrained" == CommandMethod.CONSTRAINED and f"{FeedbackMode.TIP}" == "tip"
    assert {m.value for m in CommandMethod} >= {
        "weighted_pinv",
        "min_norm",
        "geometric",
        "constrained",
    }
