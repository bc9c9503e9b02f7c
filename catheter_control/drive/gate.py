"""One commander per drive: :class:`CommanderGate` tells the commander's tendon commands from
another publisher's by their writers' sequence numbers (pure Python, no ROS import).

The ``tendon_drive`` node owns one beside its
:class:`~catheter_control.drive.supervisor.DriveSupervisor` (and
:mod:`catheter_control.drive.supervisor` re-exports it).
"""

from __future__ import annotations


class CommanderGate:
    """One commander per drive: accept the commands of the first publisher, refuse the others'
    (pure Python).

    The node gives it the publishers of the command topic on the graph (:meth:`graph`: endpoint GID
    -> node name) and, for each message, its writer's publication sequence number (:meth:`admit`).
    Jazzy's rclpy ``MessageInfo`` carries no publisher GID, so a message is told from its writer by
    the sequence numbers, which every writer counts 1, 2, 3, ... on its own:

    * the first message starts the commander's stream; the commander is the publisher on the graph
      then
      (identified once the graph lists exactly one publisher: the graph may lag the first message);
    * each message belongs to the stream it continues: the one whose last number is one below it,
      else (messages lost) the one whose last number is the nearest below it; a message continuing
      no stream (numbered at or below all of them) starts another publisher's stream. Only the
      commander's stream is accepted; the others are refused, naming the other publishers on the
      graph. This holds in whatever order the streams' messages arrive;
    * two streams at the same count (two publishers started together, in lock-step) cannot be told
      apart:
      their messages are all refused (the drive holds and says why) until one of them leaves;
    * once the commander has left the graph, the next message starts a new stream: its publisher
      takes over.

    Without sequence numbers (``None``: an rmw that gives none) every message is accepted.

    Parameters
    ----------
    topic : str
        The command topic's name, for the reasons given.
    """

    #: Streams of other publishers remembered at most (the oldest is forgotten first).
    MAX_STREAMS = 8

    def __init__(self, topic: str) -> None:
        self.topic = str(topic)
        self._publishers: dict[bytes, str] = {}
        self._commander: bytes | None = None  # endpoint GID; None: not (yet) identified
        self._commander_node = ""
        self._last_seq: int | None = None  # the commander's stream: its last sequence number
        self._others: list[int] = []  # the other publishers' streams: their last sequence numbers
        self._refused = 0
        self.took_over = (
            ""  # set by admit() when a new commander took over (for the node's log), else ""
        )

    @property
    def commander(self) -> str:
        """The commander's node name, ``"none yet"``, or ``"unidentified (...)"`` while the graph
        cannot tell."""
        if self._last_seq is None:
            return "none yet"
        if self._commander is None:
            return (
                "unidentified (publishers: "
                f"{', '.join(self._nodes(self._publishers)) or 'none listed yet'})"
            )
        return self._commander_node

    @property
    def extra(self) -> list[str]:
        """Node names of the publishers on the graph other than the commander."""
        return (
            self._nodes({g: n for g, n in self._publishers.items() if g != self._commander})
            if self._commander is not None
            else []
        )

    @property
    def refused_count(self) -> int:
        """Messages refused as another publisher's."""
        return self._refused

    def doubtful(self, seq: int | None) -> bool:
        """True when a fresh look at the graph may change what :meth:`admit` decides for ``seq`` or
        names: the
        commander unidentified or not alone, or ``seq`` not the next of its stream."""
        if self._last_seq is None or seq is None:
            return False
        return self._commander is None or len(self._publishers) != 1 or seq != self._last_seq + 1

    def graph(self, publishers: dict[bytes, str]) -> None:
        """The publishers of the topic on the graph now: endpoint GID -> node name (fully
        qualified)."""
        self._publishers = dict(publishers)
        if self._last_seq is not None and self._commander is None and len(self._publishers) == 1:
            ((self._commander, self._commander_node),) = self._publishers.items()
        if self._commander is not None and set(self._publishers) <= {self._commander}:
            self._others = []  # the others have left

    def admit(self, seq: int | None) -> str | None:
        """None if the message numbered ``seq`` (its writer's publication sequence number) is the
        commander's,
        else why it is refused (naming the other publishers)."""
        self.took_over = ""
        if seq is None:
            return None
        seq = int(seq)
        if (
            self._last_seq is not None
            and self._commander is not None
            and self._commander not in self._publishers
        ):
            self.took_over = (
                self._commander_node
            )  # the commander left the graph: the next one takes over
            self._last_seq, self._commander, self._commander_node, self._others = (
                None,
                None,
                "",
                [],
            )
        if self._last_seq is None:
            self._last_seq = seq
            self.graph(self._publishers)  # identified now if it is the only publisher
            return None
        lasts = [self._last_seq] + self._others  # index 0: the commander's stream
        owners = [k for k, last in enumerate(lasts) if last == seq - 1]  # the streams it continues
        if not owners:
            below = [last for last in lasts if last < seq]
            owners = [k for k, last in enumerate(lasts) if below and last == max(below)]
        if owners == [0]:
            self._last_seq = seq
            return None
        self._refused += 1
        lock_step = "the next of the commander's stream and of another's (publishers in lock-step)"
        if not owners and seq == self._last_seq and seq in self._others:
            why = f"numbered {seq}, {lock_step}"  # the second of two streams at the same count
        elif not owners:  # at or below every stream: another publisher's first message seen
            self._others = (self._others + [seq])[-self.MAX_STREAMS :]
            why = f"numbered {seq}, not above the commander's {self._last_seq}"
        elif 0 in owners:  # two streams at the same count: which is whose cannot be told
            self._last_seq = seq
            for k in owners[1:]:
                self._others[k - 1] = seq
            why = f"numbered {seq}, {lock_step}"
        else:
            self._others[owners[0] - 1] = seq
            why = (
                f"numbered {seq}, the next of another publisher's stream (the commander's is at "
                f"{self._last_seq})"
            )
        listed = self.extra if self._commander is not None else self._nodes(self._publishers)
        others = ", ".join(listed) or "not listed on the graph yet"
        return (
            f"{self.topic}: not from the commander {self.commander} ({why}): another publisher "
            f"({others}); "
            "one commander per drive"
        )

    @staticmethod
    def _nodes(publishers: dict[bytes, str]) -> list[str]:
        return sorted(set(publishers.values()))
