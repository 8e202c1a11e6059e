"""A rosbags typestore for the message types a log needs, built once a process.

Embedded definitions (ROS 1 connection records, rosbag2 and MCAP schemas: ``msg`` or
``idl`` text) come first; types a log does not define come from rosbags' built-in store
of the log's ROS 2 distro (Humble when unknown).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

from gridmap_cli.errors import InputError, excerpt

if TYPE_CHECKING:  # rosbags itself is imported when a store is built
    from rosbags.typesys.store import Typestore


def bind(deserialize: Callable[[bytes, str], Any], msgtype: str) -> Callable[[bytes], Any]:
    """A typestore's ``deserialize_cdr``/``deserialize_ros1`` for one message type."""

    def decode(data: bytes) -> Any:
        return deserialize(data, msgtype)

    return decode


def default_store_name(ros_distro: str | None) -> str:
    """The rosbags ``Stores`` member name for a ROS 2 distro (Humble when unknown)."""
    distro = (ros_distro or "").strip().lower()
    known = {"foxy", "galactic", "humble", "iron", "jazzy", "kilted", "dashing", "eloquent"}
    return f"ROS2_{distro.upper()}" if distro in known else "ROS2_HUMBLE"


def build_typestore(
    label: str,
    definitions: Sequence[tuple[str, str, str]],
    needed: Iterable[str],
    ros_distro: str | None = None,
) -> Typestore:
    """Return a rosbags typestore able to decode the ``needed`` message types.

    Args:
        label: file name for error messages.
        definitions: ``(msgtype, format, text)`` of the embedded definitions, format ``"msg"``
            or ``"idl"`` (ROS 1 connection definitions are ``"msg"``).
        needed: normalized message types that will be decoded; those without an embedded
            definition come from rosbags' built-in store of ``ros_distro`` (Humble default).
        ros_distro: the distro the log names, if any.

    Raises:
        InputError: an embedded definition cannot be parsed, or a needed type is unknown.
    """
    key = (tuple(definitions), frozenset(needed), ros_distro)
    store = _TYPESTORES.get(key)
    if store is None:
        # Registering types generates code (about 0.1 s a type set): do it once a process.
        store = _TYPESTORES[key] = _build_typestore(label, definitions, needed, ros_distro)
    return store


def defines_none(definitions: Sequence[tuple[str, str, str]], needed: Iterable[str]) -> bool:
    """Whether the log's ``definitions`` give none of the ``needed`` types.

    As :func:`build_typestore` counts them: an empty text defines nothing.
    """
    wanted = set(needed)
    return not any(msgtype in wanted and text.strip() for msgtype, _, text in definitions)


class BuiltinTypes:
    """rosbags' built-in store of a log's ROS 2 distro, loaded at its first use.

    For a log that defines none of the types it needs (older sqlite3 bags): loading the
    store costs 0.07 s (it imports every older distro's store), which a read whose
    messages gridmap's raw decoders all take never needs. ``needed`` must be types every
    built-in store knows (no "unknown type" error is deferred).
    """

    def __init__(self, label: str, needed: Iterable[str], ros_distro: str | None) -> None:
        self.label = label
        self.needed = frozenset(needed)
        self.ros_distro = ros_distro

    def store(self) -> Typestore:
        """The store, loaded once a process (:func:`build_typestore`'s cache)."""
        return build_typestore(self.label, (), self.needed, self.ros_distro)

    def deserialize_cdr(self, data: bytes, msgtype: str) -> Any:
        """The store's ``deserialize_cdr``."""
        return self.store().deserialize_cdr(data, msgtype)


_TYPESTORES: dict[
    tuple[tuple[tuple[str, str, str], ...], frozenset[str], str | None], Typestore
] = {}


def _build_typestore(
    label: str,
    definitions: Sequence[tuple[str, str, str]],
    needed: Iterable[str],
    ros_distro: str | None,
) -> Typestore:
    from rosbags.typesys import (
        Stores,
        TypesysError,
        get_types_from_idl,
        get_types_from_msg,
        get_typestore,
    )

    needed_set = set(needed)
    typs: dict[str, Any] = {}
    embedded: set[str] = set()
    for msgtype, fmt, text in definitions:
        if msgtype not in needed_set or msgtype in embedded or not text.strip():
            continue
        try:
            if fmt == "idl":
                sep = "=" * 80 + "\n"
                if text.startswith(f"{sep}IDL: "):
                    for part in text.split(sep)[1:]:
                        _, idl = part.split("\n", 1)
                        typs.update(get_types_from_idl(idl))
                else:
                    typs.update(get_types_from_idl(text))
            else:
                typs.update(get_types_from_msg(text, msgtype))
        except (TypesysError, ValueError, KeyError, AssertionError) as err:
            raise InputError(
                f"{label}: the embedded message definition of {excerpt(msgtype)} cannot be "
                f"parsed: {excerpt(str(err))}"
            ) from err
        embedded.add(msgtype)
    if "roslib/msg/Header" in typs:
        # ROS 1 bags from before Diamondback define ``Header`` as roslib/Header.
        typs.setdefault("std_msgs/msg/Header", typs["roslib/msg/Header"])
    missing = needed_set - embedded
    if missing:
        # Loading a built-in store costs 0.1-0.2 s (it imports every older distro's
        # store), so it is done only when the log does not define what is needed.
        builtin = get_typestore(getattr(Stores, default_store_name(ros_distro)))
        unknown = sorted(m for m in missing if m not in builtin.fielddefs)
        if unknown:
            raise InputError(
                f"{label}: no message definition for {excerpt(', '.join(unknown))} in the log, and "
                "rosbags does not know the type"
            )
        if not embedded:
            return builtin
        # The built-in definitions fill whatever the embedded ones did not define.
        for name, fielddef in builtin.fielddefs.items():
            typs.setdefault(name, fielddef)
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
    except TypesysError as err:
        raise InputError(
            f"{label}: conflicting message definitions: {excerpt(str(err))}"
        ) from err
    return store
