"""Parameter files: the strict YAML reader, rcl's section-to-node matching rules, and the checks
built on them.

The matching table is what the installed rclpy (Jazzy) does, probed with real
nodes in ``test/ros/test_parameter_file_matching.py``; here the pure-Python
matcher is held to it and to rclpy's own regex (``/*`` -> ``(/\\w+)``).
"""

from __future__ import annotations

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model.parameter_files import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    ParameterFileError,
    check_node_files,
    check_suite_files,
    compose_yaml,
    load_yaml,
    name_matches,
    name_problem,
    node_arguments,
    parameter_sections,
    rcl_pattern,
)

pytestmark = pytest.mark.unit

SUITE = ("tendon_drive", "sim_camera", "slack_estimator", "shape", "configuration_command")
NODES = ("/tendon_drive", "/fz/tendon_drive", "/ab/fz/tendon_drive", "/fz/shape")

#: section name -> which of NODES it reaches (rclpy 7.1.6, rcl 9.2 on Jazzy, probed).
MATCHES = {
    "tendon_drive": "Y...",  # a bare name is the root namespace's node only
    "/tendon_drive": "Y...",
    "fz/tendon_drive": ".Y..",  # relative namespace: rcl adds the leading /
    "/fz/tendon_drive": ".Y..",
    "/**": "YYYY",
    "**": "YYYY",
    "/**/tendon_drive": "YYY.",
    "/*/tendon_drive": ".Y..",  # exactly one namespace level
    "/*": "Y...",  # one token: a node in the root namespace
    "*": "Y...",
    "/fz/*": ".Y.Y",
    "/**/*": "YYYY",
    "/fz/**": ".Y.Y",
    "/fz/**/tendon_drive": ".Y..",
    "/**/fz/tendon_drive": ".YY.",
    "/ab/fz/tendon_drive": "..Y.",
    "/*/*": ".Y.Y",
}


@pytest.mark.parametrize("name, expected", MATCHES.items())
def test_a_section_reaches_the_nodes_rcl_gives_it_to(name, expected):
    assert "".join("Y" if name_matches(name, node) else "." for node in NODES) == expected
    assert (
        "".join("Y" if re.fullmatch(rcl_pattern(name), node, re.ASCII) else "." for node in NODES)
        == expected
    )


TOKENS = st.sampled_from(["a", "b", "*", "**"])
NAMES = st.lists(st.sampled_from(["a", "b"]), min_size=1, max_size=6)


@given(pattern=st.lists(TOKENS, min_size=1, max_size=6), node=NAMES, leading=st.booleans())
def test_the_token_matcher_is_rclpys_regex(pattern, node, leading):
    name = ("/" if leading else "") + "/".join(pattern)
    fqn = "/" + "/".join(node)
    assert name_matches(name, fqn) == (re.fullmatch(rcl_pattern(name), fqn, re.ASCII) is not None)


def test_many_wildcards_match_a_long_name_at_once():
    """rclpy's regex backtracks exponentially on ``/**/**/...``; the token matcher is linear in
    both lengths."""
    name = "/**" * 40 + "/x"
    node = "/a" * 120 + "/y"
    assert not name_matches(name, node) and name_matches(name, "/a" * 120 + "/x")


@pytest.mark.parametrize(
    "name",
    [
        "/**",
        "/*",
        "**",
        "*",
        "tendon_drive",
        "a/b/c",
        "/fz/**/*",
        "/*/*",
        "/fz/*/**",
        "/Fz/X_1",
        "_/_",
        "/**/fz/tendon_drive",
    ],
)
def test_names_rcl_accepts(name):
    assert name_problem(name) is None


@pytest.mark.parametrize(
    "name, problem",
    [
        ("/fz/tendon_*", "node name 'tendon_*' is not a ROS node name"),
        ("/9fz/x", "namespace token '9fz' is not a ROS name"),
        ("/fz/9x", "node name '9x'"),
        ("/tendon-drive", "node name 'tendon-drive'"),
        ("//x", "an empty namespace token"),
        ("/fz//x", "an empty namespace token"),
        ("x/", "node name ''"),
    ],
)
def test_names_rcl_refuses_are_named(name, problem):
    assert problem in name_problem(name)


# --------------------------------------------------------------------------------------- the
# strict reader


def write(tmp_path, text: str | bytes, name: str = "params.yaml"):
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: &x [1]\nb: *x\n", "refused at line 1, column 4: an anchor (&x) is not supported"),
        ("a: *x\n", "refused at line 1, column 4: an alias (*x) is not supported"),
        ("a: 1\nb: 2\na: 3\n", "refused at line 3, column 1: duplicate key 'a' at lines 1 and 3"),
        (
            "x:\n  y: {k: 1, k: 2}\n",
            "refused at line 2, column 13: duplicate key 'k' twice on line 2",
        ),
        ("1: a\n1.0: b\n", "duplicate key '1.0' at lines 1 and 2"),  # one key once read
        ("<<: {a: 1}\nb: 2\n", "a merge key (<<) is not supported"),
        ("? [a, b]\n: 1\n", "a list as a key is not supported"),
        (
            "a: 1\n---\nb: 2\n",
            "not valid YAML at line 2, column 1: expected a single document in the stream",
        ),
        ("a: [1, 2\n", "not valid YAML"),
        (
            "a: !!python/object:os.system x\n",
            "not valid YAML at line 1, column 4: could not determine a constructor",
        ),
    ],
)
def test_the_reader_refuses_what_rcl_refuses_or_would_lose_in_one_line(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ParameterFileError) as info:
        load_yaml(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value), str(info.value)
    assert "\n" not in str(info.value)


def test_an_anchor_is_refused_before_any_alias_expands(tmp_path):
    """A 3 kB alias bomb (a billion strings) is refused at its first anchor, nothing built."""
    bomb = "l0: &l0 [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 10)}]\n" for k in range(1, 10)
    )
    with pytest.raises(ParameterFileError, match="line 1, column 5: an anchor"):
        load_yaml(write(tmp_path, bomb))


@pytest.mark.parametrize("opening", ["[", "{a: "])
def test_nesting_is_bounded_without_recursion(tmp_path, opening):
    ok = (
        "x: "
        + opening * (MAX_DEPTH - 1)
        + "1"
        + ("]" if opening == "[" else "}") * (MAX_DEPTH - 1)
        + "\n"
    )
    assert (
        compose_yaml(write(tmp_path, ok)) is not None
    )  # the top mapping and MAX_DEPTH - 1 containers
    deep = write(tmp_path, "x: " + opening * 50_000, "deep.yaml")  # within the size limit
    column = 4 + (MAX_DEPTH - 1) * len(opening)
    with pytest.raises(
        ParameterFileError,
        match=f"refused at line 1, column {column}: nested deeper than " f"{MAX_DEPTH} levels",
    ):
        load_yaml(deep)


def test_the_size_is_checked_before_parsing(tmp_path):
    exact = "a: 1\n" + "#" * (MAX_FILE_BYTES - 6) + "\n"
    assert len(exact.encode()) == MAX_FILE_BYTES and load_yaml(write(tmp_path, exact)) == {"a": 1}
    # one byte more is refused however broken the rest is: the parser never sees it
    size = rf"larger than {MAX_FILE_BYTES // 1024} KiB \({MAX_FILE_BYTES} bytes\)"
    with pytest.raises(ParameterFileError, match=size):
        load_yaml(write(tmp_path, exact + "[", "big.yaml"))


@pytest.mark.parametrize(
    "content, message",
    [
        (bytes(range(128, 256)), r"not a text \(UTF-8\) parameter file: byte 0 is b'\\x80'"),
        (None, "cannot read the parameter file: No such file or directory"),
    ],
)
def test_unreadable_files_are_named(tmp_path, content, message):
    path = tmp_path / "missing.yaml" if content is None else write(tmp_path, content)
    with pytest.raises(ParameterFileError, match=message):
        load_yaml(path)


def test_the_reader_reads_what_pyyaml_safe_load_reads(tmp_path, default_yaml_text):
    import yaml

    assert load_yaml(write(tmp_path, default_yaml_text)) == yaml.safe_load(default_yaml_text)
    assert load_yaml(write(tmp_path, "", "empty.yaml")) is None
    text = "a: [1, 2.5, .inf, yes, '3', null]\nb: {c: {d: [[1], []]}}\n2024-01-01: x\n"
    assert load_yaml(write(tmp_path, text, "types.yaml")) == yaml.safe_load(text)


@pytest.fixture
def default_yaml_text():
    from conftest import DEFAULT_YAML

    return DEFAULT_YAML.read_text()


# ------------------------------------------------------------------------------------------- the
# sections


def test_sections_are_named_as_rcl_joins_nested_keys(tmp_path):
    text = (
        "/**:\n  ros__parameters:\n    catheter: {a: 1, b: {c: 2}}\n"
        "fz:\n  tendon_drive:\n    ros__parameters:\n      x: 1\n"
        "/ab/:\n  shape:\n    ros__parameters: {}\n"
        "tendon_drive:\n  ros__parameters:\n    y.z: 1\n"
    )
    sections = parameter_sections(write(tmp_path, text))
    assert [(s.key, s.line, s.name, s.namespace, s.node) for s in sections] == [
        ("/**", 1, "/**", "/", "**"),
        ("fz/tendon_drive", 5, "/fz/tendon_drive", "/fz", "tendon_drive"),
        ("/ab/shape", 9, "/ab/shape", "/ab", "shape"),
        ("tendon_drive", 11, "/tendon_drive", "/", "tendon_drive"),
    ]
    assert sections[0].parameters == {"catheter.a": 3, "catheter.b.c": 3}
    assert sections[3].parameters == {"y.z": 13}


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "/**:\n  ros__parameters:\n    a: {b: 1}\n    a.b: 2\n",
            "parameter 'a.b' of '/**' is given twice, at lines 3 and 4",
        ),
        (
            "/fz/x:\n  ros__parameters:\n    a: 1\nfz:\n  x:\n    ros__parameters:\n      a: 2\n",
            "parameter 'a' of '/fz/x' is given twice, at lines 3 and 7",
        ),  # one node, two spellings
        (
            "/x:\n  ros__parameters_:\n    a: 1\n",
            "key 'ros__parameters_' at line 2: did you mean ros__parameters?",
        ),
        ("ros__parameters:\n  a: 1\n", "ros__parameters at line 1 has no node name before it"),
        (
            "/fz/x:\n  tension_limit: 5.0\n",
            "'tension_limit' (line 2) under '/fz/x' is a value outside ros__parameters",
        ),
        ("/fz/x:\n", "'/fz/x' (line 1) has no ros__parameters: under it"),
        (
            "/fz/x:\n  ros__parameters: [1]\n",
            "ros__parameters at line 2: expected a mapping of parameter names, got a " "list",
        ),
        (
            "/fz/tendon_*:\n  ros__parameters: {a: 1}\n",
            "'/fz/tendon_*' (line 1) is not a node name rcl accepts",
        ),
        (
            "- 1\n",
            "expected a ROS 2 parameter file (a mapping of node names with ros__parameters: under "
            "each), got a "
            "list",
        ),
    ],
)
def test_sections_rcl_would_refuse_or_lose_are_named(tmp_path, text, message):
    with pytest.raises(ParameterFileError, match=re.escape(message)):
        parameter_sections(write(tmp_path, text))


# --------------------------------------------------------------------------------- a node's
# command line


@pytest.mark.parametrize(
    "argv, fqn, files",
    [
        ([], "/tendon_drive", ()),
        (
            ["--ros-args", "-r", "__ns:=/fz", "--params-file", "a.yaml"],
            "/fz/tendon_drive",
            ("a.yaml",),
        ),
        (
            [
                "prog",
                "--ros-args",
                "--remap",
                "__node:=left",
                "-r",
                "__ns:=/fz",
                "--params-file",
                "a.yaml",
                "--params-file",
                "b.yaml",
            ],
            "/fz/left",
            ("a.yaml", "b.yaml"),
        ),
        # rcl: the first rule that applies wins; a node prefix applies to that node only (the
        # namespace rule to the remapped name)
        (
            ["--ros-args", "-r", "shape:__ns:=/no", "-r", "__ns:=/fz", "-r", "__ns:=/late"],
            "/fz/tendon_drive",
            (),
        ),
        (["--ros-args", "-r", "tendon_drive:__node:=d2", "-r", "d2:__ns:=/q"], "/q/d2", ()),
        (["--ros-args", "-r", "__name:=d3"], "/d3", ()),
        # outside --ros-args (or after --) nothing counts; a flag's value is never read as a flag
        (
            ["--params-file", "x.yaml", "--ros-args", "-p", "a:=1", "--", "-r", "__ns:=/no"],
            "/tendon_drive",
            (),
        ),
        (
            ["--ros-args", "-p", "--params-file", "--params-file", "b.yaml"],
            "/tendon_drive",
            ("b.yaml",),
        ),
        (
            ["--ros-args", "-r", "chatter:=talk", "--log-level", "debug", "-e", "/enc"],
            "/tendon_drive",
            (),
        ),
    ],
)
def test_a_nodes_arguments_are_read_as_rcl_reads_them(argv, fqn, files):
    arguments = node_arguments(argv, "tendon_drive")
    assert (arguments.fully_qualified_name, arguments.params_files) == (fqn, files)


# --------------------------------------------------------------------------------------------- the
# checks

DRIVE_LIMIT = "  ros__parameters:\n    tension_limit: 5.0\n"


@pytest.mark.parametrize(
    "text, node",
    [
        ("tendon_drive:\n" + DRIVE_LIMIT, "/tendon_drive"),  # bare: fine in the root namespace
        ("/fz/tendon_drive:\n" + DRIVE_LIMIT, "/fz/tendon_drive"),
        ("/**/tendon_drive:\n" + DRIVE_LIMIT, "/fz/tendon_drive"),
        ("/*/tendon_drive:\n" + DRIVE_LIMIT, "/fz/tendon_drive"),
        # another instance's section beside this one's
        (
            "/left/tendon_drive:\n" + DRIVE_LIMIT + "/fz/tendon_drive:\n" + DRIVE_LIMIT,
            "/fz/tendon_drive",
        ),
        (
            "/**:\n" + DRIVE_LIMIT + "/left/shape:\n  ros__parameters: {spacing: 0.002}\n",
            "/fz/tendon_drive",
        ),
    ],
)
def test_a_node_accepts_a_file_whose_section_reaches_it(tmp_path, text, node):
    assert check_node_files([write(tmp_path, text)], node, SUITE) == []


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "tendon_drive:\n" + DRIVE_LIMIT,
            "section 'tendon_drive' (line 1) has no leading /: rcl reads it as "
            "/tendon_drive, a node in the root namespace only, not this node /fz/tendon_drive",
        ),
        (
            "/**:\n  ros__parameters: {a: 1}\n/catheter/tendon_drive:\n" + DRIVE_LIMIT,
            "section '/catheter/tendon_drive' (line 3) is for /catheter/tendon_drive, not this "
            "node /fz/tendon_drive, and "
            "no section of the file names this node, so its parameters would be lost: write "
            "'/fz/tendon_drive:' (this "
            "namespace) or '/**/tendon_drive:' (any namespace)",
        ),
        (
            "/fz/tendon_drvie:\n" + DRIVE_LIMIT,
            "section '/fz/tendon_drvie' (line 1): tendon_drvie is no node of the suite "
            "(configuration_command, shape, sim_camera, slack_estimator, tendon_drive); did you "
            "mean tendon_drive?",
        ),
        (
            "/fz/tendon_drive:\n" + DRIVE_LIMIT + "/fz/camera_x:\n" + DRIVE_LIMIT,
            "section '/fz/camera_x' (line 4): "
            "camera_x is no node of the suite (configuration_command, shape, sim_camera, "
            "slack_estimator, tendon_drive)",
        ),
    ],
)
def test_a_node_refuses_a_file_whose_section_for_it_reaches_another(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ParameterFileError) as info:
        check_node_files([path], "/fz/tendon_drive", SUITE)
    assert str(info.value).startswith(f"{path}: {message}"), info.value


def test_a_file_that_reaches_nothing_of_a_node_is_said(tmp_path):
    path = write(tmp_path, "/fz/shape:\n  ros__parameters: {spacing: 0.002}\n")
    assert check_node_files([path], "/fz/tendon_drive", SUITE) == [
        f"{path}: no section reaches this node /fz/tendon_drive (sections: '/fz/shape' (line 1)): "
        "it runs on its "
        "defaults; write '/**:' (every node) or '/fz/tendon_drive:'"
    ]


def test_a_renamed_node_knows_its_own_name(tmp_path):
    path = write(tmp_path, "/fz/left_drive:\n" + DRIVE_LIMIT)
    assert check_node_files([path], "/fz/left_drive", SUITE) == []


@pytest.mark.parametrize(
    "text",
    [
        "/**:\n" + DRIVE_LIMIT,
        "/fz/tendon_drive:\n" + DRIVE_LIMIT,
        "/fz/*:\n" + DRIVE_LIMIT,
        "fz:\n  shape:\n    ros__parameters: {a: 1}\n",
        "/**/tendon_drive:\n" + DRIVE_LIMIT,
    ],
)
def test_the_suite_accepts_sections_that_reach_its_nodes(tmp_path, text):
    check_suite_files(write(tmp_path, text), "/fz", SUITE)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "/catheter/tendon_drive:\n" + DRIVE_LIMIT,
            "section '/catheter/tendon_drive' (line 1) reaches none of the "
            "suite's nodes in /fz (/fz/tendon_drive, /fz/sim_camera, "
            "/fz/slack_estimator, /fz/shape, "
            "/fz/configuration_command); it is for /catheter/tendon_drive: write "
            "'/fz/tendon_drive:' (this namespace) or "
            "'/**/tendon_drive:' (any namespace)",
        ),
        (
            "shape:\n" + DRIVE_LIMIT,
            "section 'shape' (line 1) reaches none of the suite's nodes in /fz (/fz/tendon_drive, "
            "/fz/sim_camera, /fz/slack_estimator, /fz/shape, /fz/configuration_command); it has "
            "no leading /: rcl reads "
            "it as /shape, a node in the root namespace only",
        ),
        (
            "/**/slack_estimater:\n" + DRIVE_LIMIT,
            "; slack_estimater is no node of the suite; did you mean " "slack_estimator?",
        ),
        ("/*:\n" + DRIVE_LIMIT, "section '/*' (line 1) reaches none of the suite's nodes in /fz"),
    ],
)
def test_the_suite_refuses_a_section_that_reaches_none_of_its_nodes(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ParameterFileError) as info:
        check_suite_files(path, "/fz", SUITE)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value), info.value


def test_the_suite_in_the_root_namespace_takes_bare_names(tmp_path):
    check_suite_files(write(tmp_path, "tendon_drive:\n" + DRIVE_LIMIT), "/", SUITE)


def test_a_plant_file_must_reach_the_plant_node(tmp_path):
    common = write(tmp_path, "/**:\n" + DRIVE_LIMIT)
    check_suite_files(
        common, "/fz", SUITE, write(tmp_path, "/**:\n" + DRIVE_LIMIT, "plant.yaml"), "tendon_drive"
    )
    with pytest.raises(
        ParameterFileError,
        match="reaches none of the node it is given to in /fz " r"\(/fz/tendon_drive\)",
    ):
        check_suite_files(
            common,
            "/fz",
            SUITE,
            write(tmp_path, "/**/shape:\n" + DRIVE_LIMIT, "p2.yaml"),
            "tendon_drive",
        )
    with pytest.raises(
        ParameterFileError,
        match="no section reaches /fz/tendon_drive, the only node it is given to",
    ):
        check_suite_files(common, "/fz", SUITE, write(tmp_path, "", "p3.yaml"), "tendon_drive")
