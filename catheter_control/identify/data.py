"""Identification data: encoder readings with the tip (and configuration) measured at them.

Two sources:

* a CSV tracker log (:func:`read_csv`): a header row
  ``time,<one column per tendon>,tip_x,tip_y,tip_z`` (optionally
  ``tangent_x,tangent_y,tangent_z``), one row per sample, displacements
  positive = pulled, lengths in ``units``, the tip in the tracker's own frame;
* a rosbag2 bag recorded by this suite (:func:`read_bag`): ``<ns>/tendon_states``
  (``sensor_msgs/JointState``: position = encoder displacement [m], velocity =
  spool speed [m/s]), ``<ns>/tip_measured`` (``geometry_msgs/PoseStamped``, the
  pose's y axis = tip tangent) and/or ``<ns>/configuration_measured``
  (``std_msgs/Float64MultiArray``, NaN = not observable). Each tip measurement
  is paired, by header stamp, with the encoder reading nearest in time; only
  settled samples are kept (:class:`SettleThresholds`).

Samples are grouped into *commands* (a new command whenever the encoder
readings move, in time order), so that the validation split can hold out whole
commands: the samples of one command share its modelling error, and holding out
single samples of a command would grade the fit on data it has already seen.
The split orders the commands by their readings before its seeded draw, so it
does not depend on the order of the rows (a CSV's rows are also put in time
order on reading: a shuffled log gives the same fit).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..model.checks import parse_real
from ..model.topic_names import CONFIGURATION_MEASURED, TENDON_STATES, TIP_MEASURED

#: Unit names of :func:`read_csv` and the factor to metres.
UNITS = {"m": 1.0, "mm": 1e-3}

#: Encoder readings closer than this [m] belong to the same command.
COMMAND_TOLERANCE = 1e-6

#: Fewest samples a data set may have (the fit needs more for many parameters; it checks).
MIN_SAMPLES = 3

#: Most rows :func:`read_csv` reads unless told otherwise (``catheter_identify --max-rows``): a fit
#: costs ~7 s per 1000 samples of 21 parameters (README, "Identification"), so 10^5 rows are
#: already ~10 minutes; beyond, the log is most likely not a settled-sample log (a raw 1 kHz
#: stream: thin it to its settled samples first).
MAX_ROWS = 100_000

#: Read progress is reported every this many rows.
PROGRESS_ROWS = 50_000

#: Length resolution [m] a coordinate must keep for the fit: well below any tracker's noise.
RESOLVED_LENGTH = 1e-6
#: Largest magnitude [m] of a length in a log: beyond it a float64 no longer resolves
#: RESOLVED_LENGTH (its spacing there is |x| eps), and squares of residuals overflow long before
#: 1e300.
MAX_LENGTH = RESOLVED_LENGTH / float(np.finfo(float).eps)

#: The command that repairs a killed recorder's bag (named in read_bag's messages).
REINDEX = "bag_recorder --reindex"


@dataclass(frozen=True)
class Samples:
    """Identification samples.

    Attributes
    ----------
    displacements : ndarray, shape (N, n)
        Measured (encoder) tendon displacements ``y_hat`` [m], tendons in model order.
    tip : ndarray, shape (N, 3) or None
        Measured tracked point in the tracker's frame [m].
    tangent : ndarray, shape (N, 3) or None
        Measured unit tip tangent in the tracker's frame (NaN rows: not measured).
    configuration : ndarray, shape (N, 3m) or None
        Measured configuration in ``catheter_base`` (NaN entries: not observable).
    command : ndarray of int, shape (N,)
        Command index of each sample (the validation split holds out whole commands).
    time : ndarray, shape (N,)
        Sample time [s].
    rows : ndarray of int, shape (N,), or None
        Where each sample is in its source (the 1-based line of a CSV), for messages; None: sample
        index.
    """

    displacements: np.ndarray
    tip: np.ndarray | None
    tangent: np.ndarray | None
    configuration: np.ndarray | None
    command: np.ndarray
    time: np.ndarray
    rows: np.ndarray | None = None

    def __post_init__(self) -> None:
        y = np.asarray(self.displacements, dtype=float)
        if y.ndim != 2:
            raise ValueError(f"displacements: expected shape (N, n), got {y.shape}")
        N = y.shape[0]
        for name, width in (("tip", 3), ("tangent", 3), ("configuration", None)):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.asarray(value, dtype=float)
            if (
                value.ndim != 2
                or value.shape[0] != N
                or (width is not None and value.shape[1] != width)
            ):
                raise ValueError(
                    f"{name}: expected shape ({N}, {width or '3m'}), got {value.shape}"
                )
            object.__setattr__(self, name, value)
        if self.tip is None and self.configuration is None:
            raise ValueError(
                "samples: expected measured tip positions and/or configurations, got neither"
            )
        command = np.asarray(self.command)
        time = np.asarray(self.time, dtype=float)
        if command.shape != (N,) or time.shape != (N,):
            raise ValueError(
                f"command, time: expected shape ({N},), got {command.shape} and {time.shape}"
            )
        object.__setattr__(self, "displacements", y)
        object.__setattr__(self, "command", command.astype(int))
        object.__setattr__(self, "time", time)
        if self.rows is not None:
            rows = np.asarray(self.rows)
            if rows.shape != (N,):
                raise ValueError(f"rows: expected shape ({N},), got {rows.shape}")
            object.__setattr__(self, "rows", rows.astype(int))

    def __len__(self) -> int:
        return self.displacements.shape[0]

    @property
    def n_commands(self) -> int:
        """Number of distinct commands."""
        return int(np.unique(self.command).size)

    def subset(self, mask: np.ndarray) -> "Samples":
        """The samples where ``mask`` (boolean or index array) selects."""
        pick = lambda a: None if a is None else a[mask]  # noqa: E731
        return Samples(
            self.displacements[mask],
            pick(self.tip),
            pick(self.tangent),
            pick(self.configuration),
            self.command[mask],
            self.time[mask],
            pick(self.rows),
        )

    def where(self, k: int) -> str:
        """Sample ``k`` for a message: ``row <line>`` of a CSV, else ``sample <k>``."""
        return f"row {self.rows[k]}" if self.rows is not None else f"sample {k}"


def commands_from_displacements(
    displacements: np.ndarray, tolerance: float = COMMAND_TOLERANCE
) -> np.ndarray:
    """Command index per sample: a new command whenever any encoder reading moves by more than
    ``tolerance`` [m]."""
    y = np.asarray(displacements, dtype=float)
    if y.shape[0] == 0:
        return np.zeros(0, dtype=int)
    moved = (np.abs(np.diff(y, axis=0)) > tolerance).any(axis=1)
    return np.concatenate([[0], np.cumsum(moved)]).astype(int)


def canonical_commands(samples: Samples) -> np.ndarray:
    """The distinct command indices of ``samples`` ordered by their content, not by their numbering
    or the order of the samples: by each command's earliest sample time, then its mean reading
    (lexicographic). What the seeded split draws from; for samples in time order it is the
    commands' numbering order."""
    commands, inverse = np.unique(samples.command, return_inverse=True)
    means = np.zeros((commands.size, samples.displacements.shape[1]))
    np.add.at(means, inverse, samples.displacements)
    means /= np.bincount(inverse)[:, None]
    earliest = np.full(commands.size, np.inf)
    np.minimum.at(earliest, inverse, samples.time)
    return commands[np.lexsort([*means.T[::-1], earliest])]


def split_commands(
    samples: Samples, test_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks ``(train, test)``: a seeded random ``test_fraction`` of the commands is held
    out whole.

    The draw is over the commands in :func:`canonical_commands` order: the same samples in another
    order, or their commands numbered otherwise, give the same split.

    Raises
    ------
    ValueError
        If there are fewer than 2 commands, or ``test_fraction`` is not in [0, 1).
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction: expected a fraction in [0, 1), got {test_fraction}")
    commands = canonical_commands(samples)
    if test_fraction == 0.0:
        return np.ones(len(samples), bool), np.zeros(len(samples), bool)
    if commands.size < 2:
        raise ValueError(
            "samples: expected at least 2 commands to hold some out for validation, got "
            f"{commands.size}"
        )
    n_test = min(commands.size - 1, max(1, int(round(test_fraction * commands.size))))
    held = np.random.default_rng(seed).choice(commands, size=n_test, replace=False)
    test = np.isin(samples.command, held)
    return ~test, test


# ----------------------------------------------------------------------- CSV
#: The tracked point's columns of a CSV log (lengths, in its units).
TIP_COLUMNS = ("tip_x", "tip_y", "tip_z")
#: The optional tip tangent's columns (unitless).
TANGENT_COLUMNS = ("tangent_x", "tangent_y", "tangent_z")


def read_csv(
    path: str | Path,
    tendon_names: Sequence[str],
    units: str = "m",
    max_rows: int = MAX_ROWS,
    progress: Callable[[str], None] | None = None,
) -> Samples:
    """Read a CSV tracker log.

    Parameters
    ----------
    path : str or Path
        The file (UTF-8, a byte-order mark allowed): a header row ``time,<tendon
        names>,tip_x,tip_y,tip_z`` and optionally ``tangent_x,tangent_y,tangent_z``, in any column
        order; rows in any order. Cells are numbers in decimal or scientific notation
        (:func:`~catheter_control.model.checks.parse_real`: not ``1_5``).
    tendon_names : sequence of str
        The tendons, named as in the parameter file; the columns are returned in this order.
    units : {"m", "mm"}
        Unit of the displacement and tip columns (time is in seconds, the tangent unitless).
    max_rows : int
        Most data rows read (:data:`MAX_ROWS`); more is an error saying how to raise it.
    progress : callable, optional
        Called with a line of progress every :data:`PROGRESS_ROWS` rows (the CLI prints it on
        stderr).

    Returns
    -------
    Samples
        In metres, in time order (ties: by the other columns, so the order of the file's rows does
        not matter); commands from :func:`commands_from_displacements` (in time order); ``rows``
        the file lines.

    Raises
    ------
    ValueError
        Naming a missing or unknown column, a non-number or a length beyond :data:`MAX_LENGTH` with
        its row and column, too few or too many rows.
    """
    if units not in UNITS:
        raise ValueError(f"units: expected one of {', '.join(UNITS)}, got {units!r}")
    max_rows = int(max_rows)
    if max_rows < MIN_SAMPLES:
        raise ValueError(f"max_rows: expected at least {MIN_SAMPLES}, got {max_rows}")
    path = Path(path)
    rows, lines = _read_rows(path, max_rows, progress)
    if not rows:
        raise ValueError(
            f"{path}: empty; expected a header row time,{','.join(tendon_names)},tip_x,tip_y,tip_z"
        )
    header = [cell.strip() for cell in rows[0]]
    has_tangent = _check_header(path, header, tendon_names)
    data = _parse_rows(
        path, header, rows[1:], lines[1:], {*tendon_names, *TIP_COLUMNS}, units, progress
    )
    if data.shape[0] < MIN_SAMPLES:
        raise ValueError(
            f"{path}: too few rows: {data.shape[0]} samples, expected at least {MIN_SAMPLES}"
        )
    return _csv_samples(path, header, data, lines[1:], tendon_names, has_tangent, UNITS[units])


def _read_rows(
    path: Path, max_rows: int, progress: Callable[[str], None] | None
) -> tuple[list[list[str]], list[int]]:
    """The non-blank rows of the file (header first) and their line numbers; ValueError beyond
    ``max_rows``."""
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        # utf-8-sig: a byte-order mark (as some spreadsheet exports write) is not part of the first
        # column's name
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            for row in reader:
                if not any(cell.strip() for cell in row):
                    continue
                if len(rows) > max_rows:  # the header and max_rows data rows
                    raise ValueError(
                        f"{path}: more than {max_rows} data rows (the row limit; a fit "
                        "of that many "
                        f"samples takes tens of minutes): thin the log to its settled "
                        f"samples, or raise "
                        f"the limit (catheter_identify --max-rows)"
                    )
                rows.append(row)
                lines.append(reader.line_num)
                if progress is not None and len(rows) % PROGRESS_ROWS == 0:
                    progress(f"{path}: read {len(rows) - 1} rows")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the CSV file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text (UTF-8) CSV file: byte {exc.start}") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: not a CSV file: {exc}") from None
    return rows, lines


def _check_header(path: Path, header: list[str], tendon_names: Sequence[str]) -> bool:
    """Refuse a duplicated, missing or unknown column (ValueError); whether the tangent columns are
    there."""
    tip_columns, tangent_columns = list(TIP_COLUMNS), list(TANGENT_COLUMNS)
    expected = ["time", *tendon_names, *tip_columns]
    duplicated = sorted({c for c in header if header.count(c) > 1})
    if duplicated:
        raise ValueError(f"{path}: column {duplicated[0]!r} appears more than once in the header")
    missing = [c for c in expected if c not in header]
    if missing:
        raise ValueError(
            f"{path}: missing column {missing[0]!r}; expected the header "
            f"{','.join(expected)}[,{','.join(tangent_columns)}], got {','.join(header)}"
        )
    extra = [c for c in header if c not in expected + tangent_columns]
    if extra:
        raise ValueError(
            f"{path}: unknown column {extra[0]!r}; expected the columns "
            f"{','.join(expected)}[,{','.join(tangent_columns)}] (tendons named as in the "
            "parameter file)"
        )
    has_tangent = [c for c in tangent_columns if c in header]
    if has_tangent and len(has_tangent) != 3:
        absent = [c for c in tangent_columns if c not in header]
        raise ValueError(
            f"{path}: missing column {absent[0]!r}: a tangent needs all of "
            f"{','.join(tangent_columns)}"
        )
    return bool(has_tangent)


def _parse_rows(
    path: Path,
    header: list[str],
    rows: list[list[str]],
    lines: list[int],
    lengths: set[str],
    units: str,
    progress: Callable[[str], None] | None,
) -> np.ndarray:
    """The data rows as numbers (file units), one column per header entry; ValueError naming a bad
    cell."""
    scale = UNITS[units]
    data = np.empty((len(rows), len(header)))
    for r, row in enumerate(rows):
        line = lines[r]
        if len(row) != len(header):
            raise ValueError(
                f"{path}: row {line}: expected {len(header)} values (one per column), "
                f"got {len(row)}"
            )
        for c, cell in enumerate(row):
            try:
                value = parse_real(cell)
            except ValueError as exc:
                raise ValueError(f"{path}: row {line}, column {header[c]!r}: {exc}") from None
            if header[c] in lengths and abs(value * scale) > MAX_LENGTH:
                raise ValueError(
                    f"{path}: row {line}, column {header[c]!r}: {cell.strip()} {units} is beyond "
                    f"{MAX_LENGTH:.2g} m, where a float64 no longer resolves "
                    f"{RESOLVED_LENGTH * 1e6:g} um"
                )
            data[r, c] = value
        if progress is not None and (r + 1) % PROGRESS_ROWS == 0:
            progress(f"{path}: parsed {r + 1} of {len(rows)} rows")
    return data


def _csv_samples(
    path: Path,
    header: list[str],
    data: np.ndarray,
    lines: list[int],
    tendon_names: Sequence[str],
    has_tangent: bool,
    scale: float,
) -> Samples:
    """The parsed rows in time order as samples in metres (unit tangents); ValueError for a zero
    tangent."""
    tip_columns, tangent_columns = list(TIP_COLUMNS), list(TANGENT_COLUMNS)
    column = {name: i for i, name in enumerate(header)}
    # time order, ties by the other columns in a fixed order: the same log with its rows (or
    # columns) in another order is the same data set, sample for sample
    keys = ["time", *tendon_names, *tip_columns, *(tangent_columns if has_tangent else [])]
    order = np.lexsort(data[:, [column[k] for k in keys]].T[::-1])
    data, file_lines = data[order], np.asarray(lines)[order]
    y = data[:, [column[n] for n in tendon_names]] * scale
    tip = data[:, [column[c] for c in tip_columns]] * scale
    tangent = None
    if has_tangent:
        tangent = data[:, [column[c] for c in tangent_columns]]
        norm = np.linalg.norm(tangent, axis=1)
        if (norm < 1e-9).any():
            line = int(file_lines[np.flatnonzero(norm < 1e-9)[0]])
            raise ValueError(
                f"{path}: row {line}: tangent_x,tangent_y,tangent_z is zero; expected a direction"
            )
        tangent = tangent / norm[:, None]
    return Samples(
        y, tip, tangent, None, commands_from_displacements(y), data[:, column["time"]], file_lines
    )


# ----------------------------------------------------------------------- bag
@dataclass(frozen=True)
class SettleThresholds:
    """When a sample of a bag counts as settled (the plant at rest at its command).

    Attributes
    ----------
    speed : float
        Every spool slower than this [m/s]: the least-squares slope of its
        encoder readings over the window. Not the message's velocity field: a
        drive's velocity is often a noisy estimate (the simulated drive's reads
        ~1.5 mm/s at rest while its encoders move by 2 um).
    window : float
        The tip (and the encoders) must have been steady over the last ``window`` [s].
    tip_tolerance : float
        Steady tip: every tip measurement of the window within this [m] of their mean.
    displacement_tolerance : float
        Steady encoders: every reading of the window within this [m] of the sample's.
    max_pairing_gap : float
        A tip measurement is dropped when no encoder reading is within this [s] of its stamp.
    """

    speed: float = 1e-4
    window: float = 0.3
    tip_tolerance: float = 5e-4
    displacement_tolerance: float = 2e-5
    max_pairing_gap: float = 0.05

    def describe(self) -> str:
        """One line with every threshold and its unit (the CLI prints it)."""
        return (
            f"settled: spool speed < {self.speed * 1e3:g} mm/s, tip within "
            f"{self.tip_tolerance * 1e3:g} mm and "
            f"encoders within {self.displacement_tolerance * 1e3:g} mm over {self.window:g} s, "
            f"tip-encoder pairing gap <= {self.max_pairing_gap * 1e3:g} ms"
        )


@dataclass
class _Stream:
    stamps: list = field(default_factory=list)
    values: list = field(default_factory=list)
    extra: list = field(default_factory=list)


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def read_bag(
    path: str | Path,
    tendon_names: Sequence[str],
    thresholds: SettleThresholds | None = None,
    progress: Callable[[str], None] | None = None,
) -> Samples:
    """Read the settled samples of a bag recorded by this suite.

    Parameters
    ----------
    path : str or Path
        The bag directory (``metadata.yaml`` and its storage file).
    tendon_names : sequence of str
        The tendons in model order (names of the ``tendon_states`` message).
    thresholds : SettleThresholds, optional
        The settle detector's thresholds (defaults if None).
    progress : callable, optional
        Called with a line of progress every :data:`PROGRESS_ROWS` messages.

    Returns
    -------
    Samples
        One sample per settled tip (or configuration) measurement, with the
        encoder reading nearest to its stamp; times relative to the first encoder reading.

    Raises
    ------
    ValueError
        For a path that is not a bag, an empty bag, missing topics (named),
        tendons missing from ``tendon_states`` or too few settled samples.
    """
    from rosbags.highlevel import AnyReader  # only the bag path needs rosbags
    from rosbags.typesys import Stores, get_typestore

    thresholds = thresholds or SettleThresholds()
    path = Path(path)
    _check_bag_directory(path)
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            if reader.message_count == 0:
                raise ValueError(f"{path}: the bag is empty (no messages)")
            found = _find_topics(path, reader)
            tendon, tip, configuration = _read_streams(
                path, reader, found, list(tendon_names), progress
            )
    except ValueError:
        raise
    except Exception as exc:  # rosbags' own errors: unreadable storage, unknown types
        raise ValueError(
            f"{path}: cannot read the bag: {exc} (a killed or truncated recording? "
            "repair it with: "
            f"{REINDEX} {path})"
        ) from None
    if not tendon.stamps:
        raise ValueError(f"{path}: topic {found[TENDON_STATES][0].topic} has no messages")
    return _settled_samples(path, tendon, tip, configuration, thresholds)


def _check_bag_directory(path: Path) -> None:
    """Refuse a path that is not a whole bag directory (naming the repair of a killed recorder's
    bag)."""
    if not path.is_dir():
        raise ValueError(
            f"{path}: not a rosbag2 bag directory (expected a directory with metadata.yaml)"
        )
    if not (path / "metadata.yaml").is_file():
        storage = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
        if storage:  # what a killed recorder leaves: a storage file without its index and metadata
            raise ValueError(
                f"{path}: not a whole bag: {storage[0]} has no metadata.yaml beside it (a killed "
                f"recorder's bag); repair it with: {REINDEX} {path}"
            )
        raise ValueError(
            f"{path}: not a rosbag2 bag directory (expected a directory with metadata.yaml)"
        )


def _find_topics(path: Path, reader) -> dict[str, list]:
    """The connections of each wanted topic, in any namespace; ValueError if missing or in
    several."""
    topics = {c.topic: c for c in reader.connections}
    found = {
        suffix: [
            c for t, c in topics.items() if t.rstrip("/").endswith("/" + suffix) or t == suffix
        ]
        for suffix in (TENDON_STATES, TIP_MEASURED, CONFIGURATION_MEASURED)
    }
    if not found[TENDON_STATES]:
        raise ValueError(
            f"{path}: missing topic <ns>/{TENDON_STATES} (sensor_msgs/msg/JointState); "
            "the bag has "
            f"{', '.join(sorted(topics)) or 'no topics'}"
        )
    if not found[TIP_MEASURED] and not found[CONFIGURATION_MEASURED]:
        raise ValueError(
            f"{path}: missing topics <ns>/{TIP_MEASURED} (geometry_msgs/msg/PoseStamped) and "
            f"<ns>/{CONFIGURATION_MEASURED} (std_msgs/msg/Float64MultiArray): at least one is "
            f"needed; the bag has {', '.join(sorted(topics))}"
        )
    for suffix, connections in found.items():
        if len(connections) > 1:
            raise ValueError(
                f"{path}: several {suffix} topics ({', '.join(c.topic for c in connections)}); "
                f"expected one namespace"
            )
    return found


def _read_streams(
    path: Path,
    reader,
    found: dict[str, list],
    names: list[str],
    progress: Callable[[str], None] | None,
) -> tuple[_Stream, _Stream, _Stream]:
    """The encoder readings (in ``names`` order), tip poses and configurations of the bag, as
    read."""
    tendon, tip, configuration = _Stream(), _Stream(), _Stream()
    wanted = [c[0] for c in found.values() if c]
    index, first_names = None, None
    total = sum(c.msgcount for c in wanted)
    for count, (connection, timestamp, raw) in enumerate(
        reader.messages(connections=wanted), start=1
    ):
        if progress is not None and count % PROGRESS_ROWS == 0:
            progress(f"{path}: read {count} of {total} messages")
        msg = reader.deserialize(raw, connection.msgtype)
        if connection in found[TENDON_STATES]:
            if index is None or list(msg.name) != first_names:
                first_names = list(msg.name)
                absent = [n for n in names if n not in msg.name]
                if absent:
                    raise ValueError(
                        f"{path}: {connection.topic}: no tendon {absent[0]!r}; the message names "
                        f"{', '.join(msg.name)} (expected the parameter file's tendons)"
                    )
                index = [list(msg.name).index(n) for n in names]
            if len(msg.position) != len(msg.name):
                continue  # a malformed reading is skipped, as the nodes do
            tendon.stamps.append(_stamp(msg.header))
            tendon.values.append(np.asarray(msg.position, float)[index])
        elif connection in found[TIP_MEASURED]:
            p, o = msg.pose.position, msg.pose.orientation
            tip.stamps.append(_stamp(msg.header))
            tip.values.append([p.x, p.y, p.z])
            tip.extra.append([o.x, o.y, o.z, o.w])
        else:
            configuration.stamps.append(timestamp * 1e-9)  # no header: receive time
            configuration.values.append(np.asarray(msg.data, float))
    return tendon, tip, configuration


def _nearest(t_enc: np.ndarray, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the encoder reading nearest in time to each stamp, and the gap [s] to it."""
    right = np.clip(np.searchsorted(t_enc, stamps), 1, max(t_enc.size - 1, 1))
    left = right - 1
    pick = np.where(
        np.abs(stamps - t_enc[np.minimum(left, t_enc.size - 1)])
        <= np.abs(stamps - t_enc[np.minimum(right, t_enc.size - 1)]),
        left,
        right,
    )
    pick = np.minimum(pick, t_enc.size - 1)
    return pick, np.abs(stamps - t_enc[pick])


def _encoders_steady(
    t_enc: np.ndarray,
    y_enc: np.ndarray,
    thresholds: SettleThresholds,
    stamps: np.ndarray,
    pick: np.ndarray,
) -> np.ndarray:
    """Whether the encoders were settled around each stamp (:class:`SettleThresholds`)."""
    ok = np.empty(stamps.size, bool)
    for i, (s, k) in enumerate(zip(stamps, pick)):
        # steady over the window before the stamp and up to the pairing gap after it (the reading
        # paired may precede a ramp the measurement already caught)
        window = (t_enc >= s - thresholds.window) & (t_enc <= s + thresholds.max_pairing_gap)
        window[k] = True
        t_w, y_w = t_enc[window], y_enc[window]
        # spool speed: the slope of each encoder's readings over the window (least squares)
        speed = 0.0
        if t_w.size > 1 and np.ptp(t_w) > 0:
            dt = t_w - t_w.mean()
            speed = float(np.abs(dt @ (y_w - y_w.mean(axis=0))).max() / (dt @ dt))
        ok[i] = (
            np.abs(y_w - y_enc[k]).max() <= thresholds.displacement_tolerance
            and speed < thresholds.speed
            and s - thresholds.window >= t_enc[0]
        )
    return ok


def _settled_samples(
    path: Path, tendon: _Stream, tip: _Stream, configuration: _Stream, thresholds: SettleThresholds
) -> Samples:
    """Pair each measurement with the nearest encoder reading; keep the settled ones (module
    docstring)."""
    from scipy.spatial.transform import Rotation

    order = np.argsort(tendon.stamps, kind="stable")
    t_enc = np.asarray(tendon.stamps)[order]
    y_enc = np.asarray(tendon.values)[order]
    t0 = t_enc[0]

    measured_tip = measured_tangent = measured_q = None
    if tip.stamps:
        order_tip = np.argsort(tip.stamps, kind="stable")
        stamps = np.asarray(tip.stamps)[order_tip]
        points = np.asarray(tip.values)[order_tip]
        quaternions = np.asarray(tip.extra)[order_tip]
        pick, gap = _nearest(t_enc, stamps)
        keep = (gap <= thresholds.max_pairing_gap) & _encoders_steady(
            t_enc, y_enc, thresholds, stamps, pick
        )
        for i in np.flatnonzero(keep):
            window = (stamps >= stamps[i] - thresholds.window) & (stamps <= stamps[i])
            spread = np.linalg.norm(points[window] - points[window].mean(axis=0), axis=1).max()
            keep[i] = window.sum() >= 2 and spread <= thresholds.tip_tolerance
        norms = np.linalg.norm(quaternions, axis=1)
        good_q = norms > 1e-9
        tangents = np.full((stamps.size, 3), np.nan)
        if good_q.any():
            tangents[good_q] = Rotation.from_quat(
                quaternions[good_q] / norms[good_q, None]
            ).as_matrix()[:, :, 1]
        base_stamps, base_pick = stamps[keep], pick[keep]
        measured_tip, measured_tangent = points[keep], tangents[keep]
        if configuration.stamps:  # the configuration measured nearest in (receive) time, if any
            c_stamps = np.asarray(configuration.stamps)
            widths = {v.size for v in configuration.values}
            if len(widths) == 1:
                c_values = np.asarray(configuration.values)
                k = (
                    np.abs(c_stamps[None, :] - base_stamps[:, None]).argmin(axis=1)
                    if base_stamps.size
                    else []
                )
                measured_q = c_values[k] if base_stamps.size else np.zeros((0, widths.pop()))
    else:
        c_order = np.argsort(configuration.stamps, kind="stable")
        base_stamps_all = np.asarray(configuration.stamps)[c_order]
        widths = {v.size for v in configuration.values}
        if len(widths) != 1:
            raise ValueError(
                f"{path}: {CONFIGURATION_MEASURED} messages of different lengths {sorted(widths)}"
            )
        values = np.asarray(configuration.values)[c_order]
        pick, gap = _nearest(t_enc, base_stamps_all)
        keep = (gap <= thresholds.max_pairing_gap) & _encoders_steady(
            t_enc, y_enc, thresholds, base_stamps_all, pick
        )
        base_stamps, base_pick, measured_q = base_stamps_all[keep], pick[keep], values[keep]
    if base_stamps.size < MIN_SAMPLES:
        raise ValueError(
            f"{path}: too few settled samples: {base_stamps.size} (expected at least "
            f"{MIN_SAMPLES}; "
            f"{thresholds.describe()})"
        )
    y = y_enc[base_pick]
    # a command: readings within the encoders' steadiness of each other (their noise is not a new
    # command)
    command = commands_from_displacements(y, 2.0 * thresholds.displacement_tolerance)
    return Samples(y, measured_tip, measured_tangent, measured_q, command, base_stamps - t0)
