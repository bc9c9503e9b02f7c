"""Reading a ``tendon_command`` message for the drive: its tendon names, its efforts, its origin.

The names checked (each tendon once, none the drive does not have), the efforts taken as the
model tensions [N] of the feed-forward in the drive's tendon order, and the writer's publication
sequence number from the subscription's MessageInfo (the one-commander gate's input). Errors are
ValueErrors naming ``tendon_command``.
"""

from __future__ import annotations

from .interface import TENDON_COMMAND


def check_command_names(msg, names) -> None:
    """ValueError naming ``tendon_command`` when ``msg`` names a tendon twice or one the drive does
    not have."""
    seen, duplicated = set(), []
    for name in msg.name:
        if name in seen and name not in duplicated:
            duplicated.append(name)
        seen.add(name)
    if duplicated:
        raise ValueError(
            f"{TENDON_COMMAND.name}: tendons named more than once: {', '.join(duplicated)}; "
            f"expected each of {', '.join(names)} once"
        )
    unknown = [n for n in msg.name if n not in names]
    if unknown:
        raise ValueError(
            f"{TENDON_COMMAND.name}: unknown tendons {', '.join(unknown)}; "
            f"expected {', '.join(names)}"
        )


def publication_sequence_number(info) -> int | None:
    """The writer's publication sequence number from a subscription's MessageInfo (None when the
    rmw gives none)."""
    seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
    return seq if seq else None  # 0 / None: unknown (rmw without sequence numbers)


def command_efforts(msg, names) -> list[float] | None:
    """The command's model tensions [N] in ``names`` order, None for an empty effort (no
    feed-forward).

    Names are already checked (:func:`check_command_names`,
    ``displacements_from_joint_state``); the values are the supervisor's to check (finite, >= 0).
    """
    if len(msg.effort) == 0:
        return None
    if len(msg.effort) != len(msg.name):
        raise ValueError(
            f"{TENDON_COMMAND.name}: effort: {len(msg.name)} names but {len(msg.effort)} efforts; "
            "expected one model tension [N] per name, or none (no feed-forward)"
        )
    index = {n: i for i, n in enumerate(msg.name)}
    return [float(msg.effort[index[n]]) for n in names]
