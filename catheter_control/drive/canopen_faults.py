"""The CANopen master's fault record: the first cause of a drop-out and the drives' error codes.

A drop-out keeps its first cause (node, what happened) with the error codes known then (the
EMCYs'); the drives' ``0x603F`` are then read by SDO on a helper thread, never on the tick (a
silent node would block it for 2 x ``sdo_timeout``), and the codes found are added to the fault.
A mixin of :class:`~catheter_control.drive.canopen.CanopenDriveBackend`, whose state (locks, error
codes, pending causes, nodes) it works on.
"""

from __future__ import annotations

import threading
from typing import Mapping


class CanopenFaultRecord:
    """The fault record of :class:`~catheter_control.drive.canopen.CanopenDriveBackend` (module
    docstring)."""

    def _latch_pending(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
        if pending:
            self._record(pending[0], read_codes=True)

    def _record(self, cause: str, read_codes: bool = False) -> None:
        """Keep the first cause of a drop-out, with the error codes known now (the EMCYs');
        ``read_codes``: the drives' ``0x603F`` are then read by a helper thread, which adds the
        codes found to :attr:`fault` and the status (never on the caller's thread: a silent drive
        would block it for 2 x ``sdo_timeout``)."""
        with self._lock:
            codes = {a: int(c) for a, c in enumerate(self._error_codes) if c}
            if self._fault is None:  # the first cause is the one to report; enable() clears it
                self._fault = cause + self._codes_text(codes)
                base = self._fault if read_codes else None
            else:
                base = None
        if base is not None:
            self._start_code_reader(cause, base, set(codes))

    def _codes_text(self, codes: Mapping[int, int]) -> str:
        return (
            f"; error code {', '.join(f'{self._who(a)} 0x{c:04X}' for a, c in codes.items())}"
            if codes
            else ""
        )

    def _start_code_reader(self, cause: str, fault: str, known: set[int]) -> None:
        reader = self._code_reader
        if reader is not None and reader.is_alive():
            return  # one at a time; it reads every node anyway

        def read() -> None:
            codes = self._read_error_codes()
            new = {a: c for a, c in codes.items() if a not in known}
            with self._lock:
                if new and self._fault == fault:  # still the same drop-out (no enable() since)
                    self._fault = cause + self._codes_text(
                        {**{a: int(self._error_codes[a]) for a in known}, **new}
                    )

        self._code_reader = threading.Thread(
            target=read, name="canopen 0x603F reader", daemon=True
        )
        self._code_reader.start()

    def _read_error_codes(self) -> dict[int, int]:
        """``0x603F`` of every node by SDO (a silent node: skipped after 2 x ``sdo_timeout``);
        blocking."""
        codes = {}
        for axis, node in enumerate(self.nodes):
            if self._closed:
                break
            try:
                with self._sdo_lock:
                    code = int(node.sdo[0x603F].raw)
            except Exception:  # noqa: BLE001 - a node that does not answer: its code is unknown
                continue
            with self._lock:
                if code:
                    self._error_codes[axis] = code
            if code:
                codes[axis] = code
        return codes
