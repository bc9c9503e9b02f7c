"""A participant that advertises any type string: ``python forged_type_publisher.py PKG NAME
TOPIC``.

Another process on the graph can advertise a type that exists nowhere: the
type name a publisher announces is whatever its type support says. This one
takes ``std_msgs/msg/String``'s type support handles (Fast DDS and
introspection), copies them with the message namespace and name replaced by
``PKG`` and ``NAME``, and publishes ``String`` data under the type
``PKG/msg/NAME`` on ``TOPIC`` every 0.1 s until stdin closes. It prints
``ready`` once the publisher is on the graph.
"""

from __future__ import annotations

import ctypes
import sys
import threading

import rclpy
from std_msgs.msg import String


class TypeSupport(ctypes.Structure):
    """``rosidl_message_type_support_t`` (rosidl_runtime_c/message_type_support_struct.h,
    Jazzy)."""

    _fields_ = [
        ("typesupport_identifier", ctypes.c_char_p),
        ("data", ctypes.c_void_p),
        ("func", ctypes.c_void_p),
        ("get_type_hash_func", ctypes.c_void_p),
        ("get_type_description_func", ctypes.c_void_p),
        ("get_type_description_sources_func", ctypes.c_void_p),
    ]


HandleFunction = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p)


def forged_type(pkg: str, name: str) -> type:
    """A message class with ``String``'s conversions and a type support that names
    ``pkg/msg/name``."""
    api = ctypes.pythonapi
    api.PyCapsule_GetPointer.restype, api.PyCapsule_GetPointer.argtypes = (
        ctypes.c_void_p,
        [ctypes.py_object, ctypes.c_char_p],
    )
    api.PyCapsule_New.restype, api.PyCapsule_New.argtypes = (
        ctypes.py_object,
        [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p],
    )
    runtime = ctypes.CDLL("librosidl_runtime_c.so")
    runtime.get_message_typesupport_handle.restype = ctypes.c_void_p
    runtime.get_message_typesupport_handle.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
    type(String).__import_type_support__()  # what creating a publisher of String would do first
    real = api.PyCapsule_GetPointer(String._TYPE_SUPPORT, None)
    keep: list = []  # the forged structures live as long as the process
    handles: dict[bytes, int | None] = {}

    def forge(identifier: bytes) -> int | None:
        handle = runtime.get_message_typesupport_handle(real, identifier)
        if not handle:
            return None
        ts = TypeSupport.from_address(handle)
        # both the Fast DDS callbacks and the introspection members start with (namespace, name)
        members = (ctypes.c_void_p * 16)(*(ctypes.c_void_p * 16).from_address(ts.data))
        separator = "::" if identifier == b"rosidl_typesupport_fastrtps_c" else "__"
        strings = [
            ctypes.create_string_buffer(f"{pkg}{separator}msg".encode()),
            ctypes.create_string_buffer(name.encode()),
        ]
        members[0], members[1] = ctypes.addressof(strings[0]), ctypes.addressof(strings[1])
        forged = TypeSupport(
            ts.typesupport_identifier,
            ctypes.addressof(members),
            ts.func,
            ts.get_type_hash_func,
            ts.get_type_description_func,
            ts.get_type_description_sources_func,
        )
        keep.extend([members, strings, forged])
        return ctypes.addressof(forged)

    @HandleFunction
    def dispatch(_, identifier):
        if identifier not in handles:
            handles[identifier] = forge(identifier)
        return handles[identifier]

    real_ts = TypeSupport.from_address(real)
    top = TypeSupport(
        b"forged_dispatch",
        None,
        ctypes.cast(dispatch, ctypes.c_void_p),
        real_ts.get_type_hash_func,
        real_ts.get_type_description_func,
        real_ts.get_type_description_sources_func,
    )
    keep.extend([dispatch, top])

    class Meta(type(String)):
        _TYPE_SUPPORT = api.PyCapsule_New(ctypes.addressof(top), None, None)
        _keep = keep

    for attr in (
        "_CREATE_ROS_MESSAGE",
        "_CONVERT_FROM_PY",
        "_CONVERT_TO_PY",
        "_DESTROY_ROS_MESSAGE",
    ):
        setattr(Meta, attr, getattr(type(String), attr))
    return Meta("Forged", (String,), {})


def main() -> None:
    pkg, name, topic = sys.argv[1:4]
    forged = forged_type(pkg, name)
    rclpy.init()
    node = rclpy.create_node("forged_type_publisher")
    publisher = node.create_publisher(forged, topic, 10)
    print("ready", flush=True)
    closed = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
    while not closed.wait(0.1):
        publisher.publish(forged(data="forged"))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
