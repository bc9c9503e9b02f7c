"""The suite's arguments (issue 12 §6), checked once for ``catheter_sim`` and ``sim.launch.py``
alike."""

from __future__ import annotations

import pytest
import yaml

from catheter_control.model import default_parameters_path
from catheter_control.tools.launcher import Suite, check_namespace, suite_arguments, yaml_string


@pytest.mark.parametrize(
    "given, expected",
    [("/left", "/left"), ("left", "/left"), ("/lab/left/", "/lab/left"), ("/", "/")],
)
def test_namespaces_are_normalised(given, expected):
    assert check_namespace(given) == expected


@pytest.mark.parametrize("bad", ["", " ", "9bad", "/left arm", "/a//b", "/ünï", "/a-b"])
def test_bad_namespaces_are_named(bad):
    with pytest.raises(ValueError, match="namespace: expected"):
        check_namespace(bad)


@pytest.mark.parametrize(
    "arguments, message",
    [
        (
            {"params_file": "/nonexistent.yaml"},
            "params_file: no such parameter file /nonexistent.yaml",
        ),
        ({"storage": "bogus"}, "storage: expected 'mcap' or 'sqlite3', got 'bogus'"),
        ({"profile": "tiny"}, "profile: expected one of full, control, compact, got 'tiny'"),
        ({"manual_activation": "maybe"}, "manual_activation: expected true or false, got 'maybe'"),
        ({"foxglove_port": "70000"}, "foxglove_port: expected a TCP port"),
        ({"foxglove_port": "ws"}, "foxglove_port: expected a TCP port"),
    ],
)
def test_bad_arguments_are_refused_before_anything_starts(arguments, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        suite_arguments(**arguments)


def test_arguments_are_text_never_evaluated(tmp_path):
    args = suite_arguments(record="2024", manual_activation="TRUE", foxglove_port="0")
    assert (
        str(args["record"]) == "2024"
        and args["manual_activation"] is True
        and args["foxglove_port"] == 0
    )
    # what rcl's -p reads back (YAML) is the very string, whatever it looks like
    for text in ("2024", "true", "it's", "a: b", "~", "0x10", "'quoted'", "[1, 2]"):
        assert yaml.safe_load(yaml_string(text)) == text
    suite = Suite(record=tmp_path / "it's 2024", namespace="left")
    command = suite.command("bag_recorder")
    values = dict(a.split(":=", 1) for a in command if ":=" in a and not a.startswith("__"))
    assert yaml.safe_load(values["output"]) == str(tmp_path / "it's 2024")
    assert yaml.safe_load(values["profile"]) == "compact"
    assert "__ns:=/left" in command


def test_a_namespace_too_long_for_the_suites_names_is_refused_with_the_limit():
    """Issue 16 §4: 200 characters passed the namespace check, and configuration_command then died
    creating
    ``<ns>/configuration_command/set_parameters_atomically`` (InvalidServiceNameException)."""
    from rclpy.validate_full_topic_name import validate_full_topic_name

    with pytest.raises(ValueError) as refused:
        suite_arguments(namespace="/" + "a" * 199)
    message = str(refused.value)
    assert message.startswith("namespace: '/" + "a" * 199 + "' (200 characters) is too long")
    longest = message.split("would create ")[1].split(" (")[0]
    assert (
        len(longest) > 247
        and "characters" in message
        and "RMW_" not in message
        and "255U" not in message
    )
    # the longest namespace the message offers does fit every name of the suite
    fits = int(message.split("at most ")[1].split(" ")[0])
    assert suite_arguments(namespace="/" + "a" * (fits - 1))["namespace"] == "/" + "a" * (fits - 1)
    with pytest.raises(ValueError, match="too long"):
        suite_arguments(namespace="/" + "a" * fits)
    assert validate_full_topic_name(longest.replace("/" + "a" * 199, "/" + "a" * (fits - 1)))


def test_a_300_character_namespace_names_the_limit_in_characters():
    """Issue 16 §4: the refusal named rcl's C macro (RMW_NAMESPACE_MAX_NAME_LENGTH) instead of the
    limit."""
    with pytest.raises(ValueError) as refused:
        check_namespace("/" + "a" * 299)
    message = str(refused.value)
    assert "(300 characters)" in message and "RMW_" not in message
    assert (
        "at most 245 characters" in message
    )  # Jazzy's rmw: 255 - 8 for a topic name, 2 fewer for a namespace


@pytest.mark.parametrize(
    "where, section",
    [
        (
            "params",
            "/catheter/configuration_command:\n  ros__parameters:\n    tension_limit: 20.0\n",
        ),
        ("params", "/**/tendon_drive:\n  ros__parameters:\n    tension_limit: 15.0\n"),
        ("plant", "/catheter/tendon_drive:\n  ros__parameters:\n    tension_limit: 19.0\n"),
        ("params", "/**/configuration_command:\n  ros__parameters:\n    max_displacement: 0.03\n"),
    ],
)
def test_commander_bounds_without_their_margin_below_the_drives_are_refused_at_start(
    tmp_path, where, section
):
    """Issue 16 §1: with the commander's bound at the drive's, an unreachable goal latched the
    drive's fault.
    The files' values for each node (wildcards and the plant file included) are checked before
    anything starts."""
    params, plant = tmp_path / "params.yaml", None
    text = default_parameters_path().read_text()
    if where == "plant":
        plant = tmp_path / "plant.yaml"
        plant.write_text(section)
    else:
        text += "\n" + section
    params.write_text(text)
    suite_arguments(params_file=default_parameters_path())  # the shipped file keeps the margin
    with pytest.raises(ValueError, match=r"^params_file: configuration_command .* tendon_drive"):
        suite_arguments(params_file=params, plant_params_file=plant)
