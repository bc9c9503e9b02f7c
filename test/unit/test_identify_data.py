"""Identification data (issue 11 §2): the CSV tracker log and the bag reader with its settle
detector (no ROS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

from catheter_control.identify import SettleThresholds, read_bag, read_csv, split_commands
from catheter_control.identify.data import Samples, commands_from_displacements
from catheter_control.model.checks import parse_real

pytestmark = pytest.mark.unit

NAMES = ("tendon_0", "tendon_1", "tendon_2", "tendon_3")
HEADER = "time,tendon_0,tendon_1,tendon_2,tendon_3,tip_x,tip_y,tip_z"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ----------------------------------------------------------------------- CSV
def test_csv_is_read_in_metres_in_model_order_with_commands(tmp_path):
    # columns in another order than the model's; mm; the first two rows are one command (encoders
    # did not move)
    text = (
        "tip_z,time,tendon_3,tendon_2,tendon_1,tendon_0,tip_x,tip_y\n"
        "100.0,0.0,4.0,3.0,2.0,1.0,10.0,20.0\n"
        "100.5,0.1,4.0,3.0,2.0,1.0,10.5,20.5\n"
        "101.0,0.2,4.5,3.0,2.0,1.0,11.0,21.0\n"
    )
    s = read_csv(_write(tmp_path / "log.csv", text), NAMES, units="mm")
    np.testing.assert_allclose(s.displacements[0], [1e-3, 2e-3, 3e-3, 4e-3])
    np.testing.assert_allclose(s.tip[2], [0.011, 0.021, 0.101])
    assert s.command.tolist() == [0, 0, 1]
    assert s.tangent is None and s.configuration is None
    np.testing.assert_allclose(s.time, [0.0, 0.1, 0.2])


def test_csv_tangent_is_normalised_and_unitless(tmp_path):
    text = (
        HEADER
        + ",tangent_x,tangent_y,tangent_z\n"
        + "\n".join(f"{k},0,0,0,{k},0,0,{64 + k},0,0,2" for k in range(3))
        + "\n"
    )
    s = read_csv(_write(tmp_path / "log.csv", text), NAMES, units="mm")
    np.testing.assert_allclose(s.tangent, np.tile([0.0, 0.0, 1.0], (3, 1)))


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "time,tendon_0,tendon_1,tendon_2,tip_x,tip_y,tip_z\n0,0,0,0,0,0,0\n",
            "missing column 'tendon_3'",
        ),
        (HEADER + ",pressure\n", "unknown column 'pressure'"),
        (HEADER + ",tangent_x\n", "missing column 'tangent_y'"),
        (
            HEADER + "\n0,0,0,0,0,0,0,0\n0.1,0,0,abc,0,0,0,0\n0.2,0,0,0,0,0,0,0\n",
            "row 3, column 'tendon_2': expected a number, got 'abc'",
        ),
        (HEADER + "\n0,0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n", "row 3: expected 8 values"),
        (HEADER + "\n0,0,0,0,0,0,0,nan\n", "row 2, column 'tip_z': expected a finite number"),
        (
            HEADER + "\n0,0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0,0\n",
            "too few rows: 2 samples, expected at least 3",
        ),
        ("", "empty"),
        ("time,time,tendon_0\n", "column 'time' appears more than once"),
    ],
)
def test_bad_csv_names_what_is_wrong(tmp_path, text, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_csv(_write(tmp_path / "bad.csv", text), NAMES, units="mm")


def test_csv_unknown_units_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="units: expected one of m, mm, got 'cm'"):
        read_csv(tmp_path / "x.csv", NAMES, units="cm")
    with pytest.raises(ValueError, match="cannot read the CSV file"):
        read_csv(tmp_path / "absent.csv", NAMES)


# ----------------------------------------------------------------- commands
def test_split_holds_out_whole_commands_reproducibly():
    y = np.repeat(np.arange(20.0)[:, None] * 1e-3, 5, axis=0) * np.ones((1, 4))
    command = commands_from_displacements(y)
    assert command.max() == 19
    s = Samples(y, np.zeros((100, 3)), None, None, command, np.arange(100.0))
    train, test = split_commands(s, 0.2, seed=3)
    assert test.sum() == 20 and not (train & test).any()
    assert set(command[test]).isdisjoint(command[train])  # no command on both sides
    assert np.array_equal(split_commands(s, 0.2, seed=3)[1], test)
    with pytest.raises(ValueError, match="at least 2 commands"):
        split_commands(s.subset(command == 0), 0.2, seed=0)


# ---------------------------------------------------------------------- bags
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _header(t: float):
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    return Header(
        stamp=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id="catheter_base"
    )


def _write_bag(
    path: Path,
    ns: str = "/catheter",
    tip: bool = True,
    tendon: bool = True,
    configuration: bool = False,
    steps: int = 4,
) -> list[np.ndarray]:
    """A bag as the suite records it: encoders at 100 Hz stepping through ``steps`` commands (0.1 s
    ramps, 1 s
    holds), the tip at 30 Hz (moving with the ramp, still during the hold). Returns the held
    displacements."""
    JointState = TYPESTORE.types["sensor_msgs/msg/JointState"]
    PoseStamped = TYPESTORE.types["geometry_msgs/msg/PoseStamped"]
    Pose = TYPESTORE.types["geometry_msgs/msg/Pose"]
    Point = TYPESTORE.types["geometry_msgs/msg/Point"]
    Quaternion = TYPESTORE.types["geometry_msgs/msg/Quaternion"]
    Float64MultiArray = TYPESTORE.types["std_msgs/msg/Float64MultiArray"]
    Layout = TYPESTORE.types["std_msgs/msg/MultiArrayLayout"]
    holds = [np.array([k, 0.5 * k, 0.0, 0.25 * k]) * 1e-3 for k in range(1, steps + 1)]
    period, ramp = 1.1, 0.1

    def y_at(t):
        k = min(int(t // period), steps - 1)
        previous = holds[k - 1] if k else np.zeros(4)
        u = min((t - k * period) / ramp, 1.0)
        return previous + u * (holds[k] - previous), (
            holds[k] - previous
        ) / ramp if u < 1.0 else np.zeros(4)

    with Writer(path, version=9) as writer:
        c_enc = (
            writer.add_connection(
                f"{ns}/tendon_states", "sensor_msgs/msg/JointState", typestore=TYPESTORE
            )
            if tendon
            else None
        )
        c_tip = (
            writer.add_connection(
                f"{ns}/tip_measured", "geometry_msgs/msg/PoseStamped", typestore=TYPESTORE
            )
            if tip
            else None
        )
        c_q = (
            writer.add_connection(
                f"{ns}/configuration_measured",
                "std_msgs/msg/Float64MultiArray",
                typestore=TYPESTORE,
            )
            if configuration
            else None
        )
        c_other = writer.add_connection(
            "/other", "std_msgs/msg/Float64MultiArray", typestore=TYPESTORE
        )
        end = steps * period
        for t in np.arange(0.0, end, 0.01):
            y, v = y_at(t)
            msg = JointState(
                header=_header(t), name=list(NAMES), position=y, velocity=v, effort=np.zeros(4)
            )
            if c_enc is not None:
                writer.write(
                    c_enc,
                    int(t * 1e9) + 1000,
                    TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"),
                )
        for t in np.arange(0.005, end, 1 / 30):
            y, _ = y_at(t)
            p = Point(x=float(y[0]), y=0.8, z=float(y[1]))  # the tip follows the encoders
            pose = PoseStamped(
                header=_header(t),
                pose=Pose(position=p, orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
            )
            if c_tip is not None:
                writer.write(
                    c_tip,
                    int(t * 1e9) + 2000,
                    TYPESTORE.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped"),
                )
            if c_q is not None:
                q = Float64MultiArray(
                    layout=Layout(dim=[], data_offset=0), data=np.r_[y[:3] * 10, np.nan, 0, 0]
                )
                writer.write(
                    c_q,
                    int(t * 1e9) + 3000,
                    TYPESTORE.serialize_cdr(q, "std_msgs/msg/Float64MultiArray"),
                )
        writer.write(
            c_other,
            1,
            TYPESTORE.serialize_cdr(
                Float64MultiArray(layout=Layout(dim=[], data_offset=0), data=np.zeros(1)),
                "std_msgs/msg/Float64MultiArray",
            ),
        )
    return holds


def test_bag_keeps_settled_samples_paired_with_the_nearest_encoder_reading(tmp_path):
    holds = _write_bag(tmp_path / "bag", configuration=True)
    thresholds = SettleThresholds()
    s = read_bag(tmp_path / "bag", NAMES, thresholds)
    assert s.n_commands == 4
    # every kept sample sits in a hold, settled for the window: its encoder reading is a held one,
    # its tip too
    for y, tip in zip(s.displacements, s.tip):
        assert min(np.abs(y - h).max() for h in holds) < 1e-12
        np.testing.assert_allclose(tip, [y[0], 0.8, y[1]], atol=1e-12)
    # a hold lasts 1.0 s after its ramp; the window 0.3 s: about 0.7 s x 30 Hz samples of each
    per_command = np.bincount(s.command)
    assert ((per_command >= 18) & (per_command <= 23)).all(), per_command
    np.testing.assert_allclose(s.tangent, np.tile([0.0, 1.0, 0.0], (len(s), 1)))
    assert s.configuration.shape == (len(s), 6) and np.isnan(s.configuration[:, 3]).all()


def test_bag_with_configuration_only(tmp_path):
    _write_bag(tmp_path / "bag", tip=False, configuration=True)
    s = read_bag(tmp_path / "bag", NAMES)
    assert s.tip is None and s.n_commands == 4 and s.configuration.shape[1] == 6


def test_bag_errors_name_what_is_missing(tmp_path):
    with pytest.raises(ValueError, match="not a rosbag2 bag directory"):
        read_bag(tmp_path, NAMES)
    _write_bag(tmp_path / "no_enc", tendon=False)
    with pytest.raises(ValueError, match="missing topic <ns>/tendon_states"):
        read_bag(tmp_path / "no_enc", NAMES)
    _write_bag(tmp_path / "no_tip", tip=False)
    with pytest.raises(
        ValueError, match="missing topics <ns>/tip_measured .* and <ns>/configuration_measured"
    ):
        read_bag(tmp_path / "no_tip", NAMES)
    with Writer(tmp_path / "empty", version=9) as writer:
        writer.add_connection(
            "/catheter/tendon_states", "sensor_msgs/msg/JointState", typestore=TYPESTORE
        )
    with pytest.raises(ValueError, match="the bag is empty"):
        read_bag(tmp_path / "empty", NAMES)
    _write_bag(tmp_path / "ok")
    with pytest.raises(ValueError, match="no tendon 'cable_9'"):
        read_bag(tmp_path / "ok", ("cable_9",))
    # a settle window longer than any hold: nothing is settled, and the message gives the
    # thresholds
    with pytest.raises(ValueError, match="too few settled samples: 0 .*over 2 s"):
        read_bag(tmp_path / "ok", NAMES, SettleThresholds(window=2.0))


# ------------------------------------------------- the suite's excitation bag
def test_reads_the_suites_excitation_bag(tmp_path):
    """test/data/identify_bag (make_identify_bag.py): 20 settled commands of catheter_demo
    --scenario excite.

    The drive's velocity field reads ~1.5 mm/s at rest there: the settle detector uses the
    encoders' slope."""
    import json

    root = Path(__file__).resolve().parents[1] / "data"
    truth = json.loads((root / "identify_bag.json").read_text())
    s = read_bag(root / "identify_bag", NAMES)
    held = [c for c in truth["commands"] if c["settled"]]
    assert 20 <= s.n_commands <= len(held) + 1  # + the initial zero command
    # every kept sample lies in a recorded hold window (ROS times)
    start = min(c["hold_start"] for c in held)
    for t in s.time[s.time > 0] + 0.0:
        assert any(c["hold_start"] - start - 1.0 <= t for c in held)
    assert s.tip is not None and s.configuration is not None and s.configuration.shape[1] == 9


# -------------------------------------------------------- numbers, order, limits (issue 16 §4)
@pytest.mark.parametrize(
    "text, value",
    [
        ("1.5", 1.5),
        (" -2e-3 ", -2e-3),
        (".5", 0.5),
        ("1.", 1.0),
        ("+3", 3.0),
        ("6.02E23", 6.02e23),
        ("0", 0.0),
    ],
)
def test_parse_real_reads_decimal_and_scientific_notation(text, value):
    assert parse_real(text) == value


@pytest.mark.parametrize(
    "text", ["1_5", "0x10", "", "1e", "1.5.3", "--1", "1,5", "one", "1e5_0", "٣"]
)
def test_parse_real_refuses_what_float_would_take_or_is_no_number(text):
    with pytest.raises(
        ValueError, match="expected a number, got .* \\(decimal or scientific notation\\)"
    ):
        parse_real(text)


@pytest.mark.parametrize("text", ["nan", "-inf", "Infinity", "1e400"])
def test_parse_real_refuses_non_finite_unless_asked(text):
    with pytest.raises(ValueError, match="expected a finite number"):
        parse_real(text)
    assert not np.isfinite(parse_real(text, finite=False))


def _log(n: int, start: int = 0) -> list[str]:
    # two samples per command
    return [
        f"{0.1 * k:.1f},{(k // 2) % 5},0,0,{k // 2 % 5},{k},1,2" for k in range(start, start + n)
    ]


def test_csv_byte_order_mark_is_not_part_of_the_first_column(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\n".join([HEADER, *_log(4)]) + "\n").encode())
    assert len(read_csv(path, NAMES, "mm")) == 4


def test_csv_numbers_are_strict_and_huge_lengths_are_named(tmp_path):
    rows = _log(4)
    rows[2] = "0.2,1,0,0,1,2,1_5,2"
    with pytest.raises(ValueError, match=r"row 4, column 'tip_y': expected a number, got '1_5'"):
        read_csv(_write(tmp_path / "a.csv", "\n".join([HEADER, *rows]) + "\n"), NAMES, "mm")
    rows = _log(4)
    rows[1] = rows[1][: rows[1].rindex(",")] + ",1e300"
    with pytest.raises(ValueError, match=r"row 3, column 'tip_z': 1e300 mm is beyond 4.5e\+09 m"):
        read_csv(_write(tmp_path / "b.csv", "\n".join([HEADER, *rows]) + "\n"), NAMES, "mm")


def test_csv_rows_name_the_file_line_with_blank_lines_between(tmp_path):
    text = HEADER + "\n\n" + "\n\n".join(_log(3)) + "\n0.9,0,0,x,0,0,0,0\n"
    with pytest.raises(ValueError, match="row 8, column 'tendon_2'"):
        read_csv(_write(tmp_path / "c.csv", text), NAMES)
    s = read_csv(_write(tmp_path / "d.csv", HEADER + "\n\n" + "\n\n".join(_log(3)) + "\n"), NAMES)
    assert s.rows.tolist() == [3, 5, 7]


def test_csv_row_limit_is_documented_default_and_can_be_raised(tmp_path):
    from catheter_control.identify.data import MAX_ROWS

    path = _write(
        tmp_path / "long.csv", "\n".join([HEADER, *(["0,0,0,0,0,0,0,0"] * (MAX_ROWS + 1))]) + "\n"
    )
    with pytest.raises(ValueError, match=f"more than {MAX_ROWS} data rows .*--max-rows"):
        read_csv(path, NAMES)
    lines = []
    s = read_csv(path, NAMES, max_rows=MAX_ROWS + 1, progress=lines.append)
    assert len(s) == MAX_ROWS + 1 and lines and all(str(path) in line for line in lines)


def test_csv_in_any_row_order_is_the_same_samples(tmp_path):
    rows = _log(20)
    a = read_csv(_write(tmp_path / "a.csv", "\n".join([HEADER, *rows]) + "\n"), NAMES)
    order = np.random.default_rng(0).permutation(len(rows))
    b = read_csv(
        _write(tmp_path / "b.csv", "\n".join([HEADER, *(rows[k] for k in order)]) + "\n"), NAMES
    )
    for field in ("displacements", "tip", "command", "time"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.command.tolist() == [
        k // 2 for k in range(20)
    ]  # two samples per command, in time order


def test_split_does_not_depend_on_the_order_or_numbering_of_the_samples():
    y = np.repeat(np.arange(20.0)[:, None] * 1e-3, 5, axis=0) * np.ones((1, 4))
    s = Samples(
        y, np.zeros((100, 3)), None, None, commands_from_displacements(y), np.arange(100.0)
    )
    order = np.random.default_rng(1).permutation(100)
    renumbered = (19 - s.command)[order]  # other numbers for the same commands, samples shuffled
    t = Samples(y[order], np.zeros((100, 3)), None, None, renumbered, np.arange(100.0)[order])
    held_a = {tuple(r) for r in y[split_commands(s, 0.2, seed=3)[1]]}
    held_b = {tuple(r) for r in t.displacements[split_commands(t, 0.2, seed=3)[1]]}
    assert held_a == held_b and len(held_a) == 4


def test_a_killed_or_truncated_bag_names_the_repair(tmp_path):
    _write_bag(tmp_path / "bag")
    (storage,) = (tmp_path / "bag").glob("*.db3")
    storage.write_bytes(storage.read_bytes()[:4096])
    with pytest.raises(
        ValueError, match="cannot read the bag: .*repair it with: bag_recorder --reindex"
    ):
        read_bag(tmp_path / "bag", NAMES)
    (tmp_path / "bag" / "metadata.yaml").unlink()
    with pytest.raises(
        ValueError, match=r"not a whole bag: .*\.db3 has no metadata.yaml .*bag_recorder --reindex"
    ):
        read_bag(tmp_path / "bag", NAMES)


def test_a_long_bag_read_reports_its_progress(tmp_path, monkeypatch):
    import catheter_control.identify.data as data

    _write_bag(tmp_path / "bag")
    monkeypatch.setattr(
        data, "PROGRESS_ROWS", 100
    )  # the bag has ~580 messages of the wanted topics
    lines = []
    read_bag(tmp_path / "bag", NAMES, progress=lines.append)
    assert len(lines) == 5 and lines[0].endswith("read 100 of 572 messages"), lines
