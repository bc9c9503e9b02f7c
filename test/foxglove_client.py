"""A client of the Foxglove WebSocket protocol for the tests (issue 12 §3), as the Foxglove app
speaks it.

It reads the server's ``serverInfo`` and ``advertise``, subscribes to every
channel, and decodes every binary message-data frame (opcode 0x01, uint32
subscription id, uint64 log time, payload) by the channel's encoding: JSON,
or protobuf decoded with the FileDescriptorSet the server advertised (a small
reader of the protobuf wire format; the ``protobuf`` package is not a
dependency of the suite). Used by test/ros/test_foxglove_view.py and
test/system/test_foxglove_view_process.py.
"""

from __future__ import annotations

import base64
import json
import struct
import threading

import numpy as np
from scipy.spatial.transform import Rotation

from catheter_control.ros.foxglove import SUBPROTOCOL


# ------------------------------------------------------------------ protobuf wire format
# (descriptor-driven)
# Field numbers of google/protobuf/descriptor.proto (stable since proto2).
_SCALARS = {
    1: "<d",
    2: "<f",
    6: "<Q",
    7: "<I",
    15: "<i",
    16: "<q",
}  # double float fixed64 fixed32 sfixed32/64
_VARINTS = {3, 4, 5, 8, 13, 14, 17, 18}  # int64 uint64 int32 bool uint32 enum sint32 sint64
_MESSAGE, _STRING, _BYTES = 11, 9, 12
_REPEATED = 3


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[i]
        value |= (b & 0x7F) << shift
        i += 1
        if not b & 0x80:
            return value, i
        shift += 7


def wire_fields(buf: bytes):
    """``(field number, wire type, raw value)`` of each field of a protobuf message, in order."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = buf[i : i + 8], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i : i + n], i + n
        elif wire == 5:
            value, i = buf[i : i + 4], i + 4
        else:
            raise ValueError(f"unsupported wire type {wire}")
        yield number, wire, value


def _signed(value: int, kind: int) -> int | bool:
    if kind == 8:
        return bool(value)
    if kind in (17, 18):  # zigzag
        return (value >> 1) ^ -(value & 1)
    if kind in (3, 5) and value >= 1 << 63:
        return value - (1 << 64)
    return value


class ProtobufSchemas:
    """The message types of a FileDescriptorSet (as the Foxglove server advertises it), and a
    decoder for them."""

    def __init__(self, descriptor_set: bytes) -> None:
        self.types: dict[
            str, dict[int, tuple[str, int, int, str]]
        ] = {}  # full name -> number -> field
        for number, _, file in wire_fields(descriptor_set):
            if number == 1:
                package = ""
                messages = []
                for n, _, v in wire_fields(file):
                    if n == 2:
                        package = v.decode()
                    elif n == 4:
                        messages.append(v)
                for message in messages:
                    self._add(package, message)

    def _add(self, scope: str, descriptor: bytes) -> None:
        name, fields, nested = "", {}, []
        for n, _, v in wire_fields(descriptor):
            if n == 1:
                name = v.decode()
            elif n == 2:
                field = {k: val for k, _, val in wire_fields(v)}
                fields[field[3]] = (
                    field[1].decode(),
                    field.get(4, 1),
                    field[5],
                    field.get(6, b"").decode().lstrip("."),
                )
            elif n == 3:
                nested.append(v)
        full = f"{scope}.{name}" if scope else name
        self.types[full] = fields
        for message in nested:
            self._add(full, message)

    def decode(self, type_name: str, buf: bytes) -> dict:
        """The message as a dict (absent scalars at their proto3 default, absent messages None,
        repeated lists)."""
        fields = self.types[type_name]
        out = {}
        for name, label, kind, sub in fields.values():
            out[name] = (
                []
                if label == _REPEATED
                else (
                    None
                    if kind == _MESSAGE
                    else ""
                    if kind == _STRING
                    else b""
                    if kind == _BYTES
                    else 0
                )
            )
        for number, wire, raw in wire_fields(buf):
            if number not in fields:
                continue
            name, label, kind, sub = fields[number]
            if kind == _MESSAGE:
                values = [self.decode(sub, raw)]
            elif kind == _STRING:
                values = [raw.decode()]
            elif kind == _BYTES:
                values = [bytes(raw)]
            elif wire == 2:  # a packed repeated scalar
                if kind in _SCALARS:
                    fmt = _SCALARS[kind]
                    values = [v for (v,) in struct.iter_unpack(fmt, raw)]
                else:
                    values, i = [], 0
                    while i < len(raw):
                        v, i = _varint(raw, i)
                        values.append(_signed(v, kind))
            elif kind in _SCALARS:
                values = [struct.unpack(_SCALARS[kind], raw)[0]]
            else:
                values = [_signed(raw, kind)]
            if label == _REPEATED:
                out[name].extend(values)
            else:
                out[name] = values[-1]
        return out


# ------------------------------------------------------------------ a Foxglove WebSocket client
class FoxgloveClient:
    """A client of the Foxglove WebSocket protocol in a thread: subscribes to every channel,
    decodes every message.

    ``messages[topic]`` is the list of decoded messages (dicts) of each channel,
    newest last; ``channels[topic]`` the channel as advertised.
    """

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        from websockets.sync.client import connect

        # proxy=None: a loopback server, never through a proxy of the environment
        self.ws = connect(
            url,
            subprotocols=[SUBPROTOCOL],
            proxy=None,
            open_timeout=timeout,
            legacy=True,
            max_size=64 * 1024 * 1024,
        )
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.messages: dict[str, list] = {}
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._by_subscription: dict[int, tuple[dict, ProtobufSchemas | None]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self._stop.is_set():
            try:
                frame = self.ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            try:
                self._handle(frame)
            except (
                Exception
            ) as exc:  # a decoding failure is the test's to report, not the thread's end
                self.errors.append(f"{type(exc).__name__}: {exc}")

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            op = json.loads(frame)
            if op["op"] == "serverInfo":
                self.server_info = op
            elif op["op"] == "advertise":
                subscriptions = []
                for channel in op["channels"]:
                    sid = len(self._by_subscription) + 1
                    schemas = None
                    if channel["encoding"] == "protobuf":
                        schemas = ProtobufSchemas(base64.b64decode(channel["schema"]))
                    with self._lock:
                        self._by_subscription[sid] = (channel, schemas)
                        self.channels[channel["topic"]] = channel
                        self.messages.setdefault(channel["topic"], [])
                    subscriptions.append({"id": sid, "channelId": channel["id"]})
                self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            return
        opcode = frame[0]
        if opcode != 0x01:  # only message data is subscribed to
            return
        sid, log_time = struct.unpack_from("<IQ", frame, 1)
        payload = frame[13:]
        channel, schemas = self._by_subscription[sid]
        if channel["encoding"] == "json":
            message = json.loads(payload)
        else:
            message = schemas.decode(channel["schemaName"], payload)
        with self._lock:
            self.messages[channel["topic"]].append(message)

    def latest(self, topic: str):
        with self._lock:
            received = self.messages.get(topic, [])
            return received[-1] if received else None

    def all(self, topic: str) -> list:
        with self._lock:
            return list(self.messages.get(topic, []))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.ws.close()


def entity(scene: dict | None, ident: str) -> dict | None:
    """The entity ``ident`` of a decoded SceneUpdate (None if absent)."""
    if scene is None:
        return None
    return next((e for e in scene["entities"] if e["id"] == ident), None)


def metadata(e: dict) -> dict[str, str]:
    return {kv["key"]: kv["value"] for kv in e["metadata"]}


def line_points(e: dict) -> np.ndarray:
    return np.array([[p["x"], p["y"], p["z"]] for p in e["lines"][0]["points"]])


def position(pose: dict) -> np.ndarray:
    p = pose["position"]
    return np.array([p["x"], p["y"], p["z"]])


def rotation(pose: dict) -> Rotation:
    o = pose["orientation"]
    return Rotation.from_quat([o["x"], o["y"], o["z"], o["w"]])
