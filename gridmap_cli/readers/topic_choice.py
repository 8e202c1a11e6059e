"""Which topics of a container log a reader decodes: scans, TF, and one pose topic.

The readers pass a ``topic -> normalized message type`` map (see :mod:`.message_types`).
A requested topic matches with or without its leading ``/``; one that matches nothing is
refused naming the closest topic of the log.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass, field

from gridmap_cli.errors import InputError, excerpt
from gridmap_cli.readers.base import ReadOptions, ReadPlan
from gridmap_cli.readers.message_types import ODOM_TYPES, POSE_TYPES, SCAN_TYPES, TF_TYPES

#: Topics named at most in one error message; the rest are counted.
LISTED_TOPICS = 20


@dataclass
class TopicPlan:
    """Which topics a reader decodes, and what it noted while choosing them."""

    scan_topics: list[str]
    tf_topics: list[str]
    pose_topics: list[str]
    notes: list[str] = field(default_factory=list)

    @property
    def all_topics(self) -> list[str]:
        """Every topic to decode."""
        return [*self.scan_topics, *self.tf_topics, *self.pose_topics]


def _listing(topics: Iterable[str]) -> str:
    """The names, sorted and each cut to a readable length (a damaged log's may be long)."""
    names = sorted(excerpt(name) for name in topics)
    if len(names) > LISTED_TOPICS:
        names[LISTED_TOPICS:] = [f"and {len(names) - LISTED_TOPICS} more"]
    return ", ".join(names) if names else "none"


def scan_topics_of(types: dict[str, str]) -> list[str]:
    """The topics (sorted) of a ``topic -> normalized type`` map that carry laser scans."""
    return sorted(t for t, m in types.items() if m in SCAN_TYPES)


def odom_topics_of(types: dict[str, str]) -> list[str]:
    """The odometry topics (sorted)."""
    return sorted(t for t, m in types.items() if m in ODOM_TYPES)


def pose_topics_of(types: dict[str, str]) -> list[str]:
    """The odometry and pose topics (sorted)."""
    return sorted(t for t, m in types.items() if m in POSE_TYPES)


def auto_pose_topic(types: dict[str, str]) -> str | None:
    """The pose topic used when none is asked for: the only Odometry topic, else none."""
    odoms = odom_topics_of(types)
    return odoms[0] if len(odoms) == 1 else None


def resolve_topic(name: str, topics: Iterable[str]) -> str | None:
    """The log's spelling of topic ``name``: ``name`` itself, else with or without its ``/``.

    ``scan`` names ``/scan`` (and ``/scan`` names ``scan``), as frame names already match
    with or without the leading slash. None when no topic, or more than one, matches.
    """
    names = set(topics)
    if name in names:
        return name
    key = name.lstrip("/")
    matches = [topic for topic in names if topic.lstrip("/") == key]
    return matches[0] if len(matches) == 1 else None


def closest_topic(name: str, *candidates: Iterable[str]) -> str | None:
    """The topic closest to a misspelt ``name`` (difflib), or None when nothing is close.

    The candidate lists are tried in turn: the first with a close topic gives it.
    """
    for topics in candidates:
        by_key = {topic.lstrip("/"): topic for topic in topics}
        close = difflib.get_close_matches(name.lstrip("/"), list(by_key), n=1)
        if close:
            return by_key[close[0]]
    return None


def _missing(label: str, what: str, name: str, present: list[str], types: dict[str, str]) -> str:
    closest = closest_topic(name, present, types)
    hint = f" (did you mean {closest}?)" if closest else ""
    return (
        f"{label}: {what} {excerpt(name)} is not in the log{hint}; "
        f"{what}s present: {_listing(present)}"
    )


def select_topics(label: str, types: dict[str, str], options: ReadOptions,
                  plan: ReadPlan | None = None) -> TopicPlan:
    """Choose the topics to decode from ``types`` (topic -> normalized message type).

    Scans: the topics given in ``options.scan_topics``, else the only scan topic. TF topics
    always. Pose topics: ``plan.odom_topic``, else the only Odometry topic, and only when
    the pose source may use them (``auto``/``odom``, or a topic was asked for).

    Raises:
        InputError: no scan topic, several without a choice, or a requested topic missing
            or of the wrong type.
    """
    present_scans = scan_topics_of(types)
    if options.scan_topics:
        scans = []
        for requested in options.scan_topics:
            topic = resolve_topic(requested, types)
            if topic is None:
                raise InputError(_missing(label, "scan topic", requested, present_scans, types))
            if types[topic] not in SCAN_TYPES:
                raise InputError(
                    f"{label}: topic {topic} is {excerpt(types[topic])}, not a laser scan; "
                    f"scan topics present: {_listing(present_scans)}"
                )
            if topic not in scans:
                scans.append(topic)
    elif not present_scans:
        raise InputError(
            f"{label}: no LaserScan topic in the log; topics: "
            f"{_listing(f'{t} ({m})' for t, m in types.items())}"
        )
    elif len(present_scans) > 1:
        raise InputError(
            f"{label}: several laser scan topics ({_listing(present_scans)}); "
            "choose with --scan-topic (it may be given several times)"
        )
    else:
        scans = present_scans

    tf_topics = sorted(t for t, m in types.items() if m in TF_TYPES)
    notes: list[str] = []
    pose_topics: list[str] = []
    plan = plan or ReadPlan()
    if plan.odom_topic:
        topic = resolve_topic(plan.odom_topic, types)
        if topic is None:
            present = pose_topics_of(types)
            raise InputError(_missing(label, "pose topic", plan.odom_topic, present, types))
        if types[topic] not in POSE_TYPES:
            raise InputError(
                f"{label}: topic {topic} is {excerpt(types[topic])}, not an odometry or pose "
                "message; "
                f"odometry/pose topics present: {_listing(pose_topics_of(types))}"
            )
        pose_topics = [topic]
    elif plan.pose_source in ("auto", "odom"):
        auto = auto_pose_topic(types)
        if auto is not None:
            pose_topics = [auto]
        elif len(odoms := odom_topics_of(types)) > 1:
            notes.append(
                f"several odometry topics ({_listing(odoms)}); none used, choose with "
                "--odom-topic"
            )
    return TopicPlan(scans, tf_topics, pose_topics, notes)
