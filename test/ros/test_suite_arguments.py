"""The suite's arguments (issue 12 §6), checked once for ``catheter_sim`` and ``sim.launch.py`` alike."""

from __future__ import annotations

import pytest
import yaml

from catheter_control.tools.launcher import Suite, check_namespace, suite_arguments, yaml_string


@pytest.mark.parametrize("given, expected", [("/left", "/left"), ("left", "/left"), ("/lab/left/", "/lab/left"),
                                             ("/", "/")])
def test_namespaces_are_normalised(given, expected):
    assert check_namespace(given) == expected


@pytest.mark.parametrize("bad", ["", " ", "9bad", "/left arm", "/a//b", "/ünï", "/a-b"])
def test_bad_namespaces_are_named(bad):
    with pytest.raises(ValueError, match="namespace: expected"):
        check_namespace(bad)


@pytest.mark.parametrize("arguments, message", [
    ({"params_file": "/nonexistent.yaml"}, "params_file: no such parameter file /nonexistent.yaml"),
    ({"storage": "bogus"}, "storage: expected 'mcap' or 'sqlite3', got 'bogus'"),
    ({"profile": "tiny"}, "profile: expected one of full, control, compact, got 'tiny'"),
    ({"manual_activation": "maybe"}, "manual_activation: expected true or false, got 'maybe'"),
    ({"foxglove_port": "70000"}, "foxglove_port: expected a TCP port"),
    ({"foxglove_port": "ws"}, "foxglove_port: expected a TCP port"),
])
def test_bad_arguments_are_refused_before_anything_starts(arguments, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        suite_arguments(**arguments)


def test_arguments_are_text_never_evaluated(tmp_path):
    args = suite_arguments(record="2024", manual_activation="TRUE", foxglove_port="0")
    assert str(args["record"]) == "2024" and args["manual_activation"] is True and args["foxglove_port"] == 0
    # what rcl's -p reads back (YAML) is the very string, whatever it looks like
    for text in ("2024", "true", "it's", "a: b", "~", "0x10", "'quoted'", "[1, 2]"):
        assert yaml.safe_load(yaml_string(text)) == text
    suite = Suite(record=tmp_path / "it's 2024", namespace="left")
    command = suite.command("bag_recorder")
    values = dict(a.split(":=", 1) for a in command if ":=" in a and not a.startswith("__"))
    assert yaml.safe_load(values["output"]) == str(tmp_path / "it's 2024")
    assert yaml.safe_load(values["profile"]) == "compact"
    assert "__ns:=/left" in command
