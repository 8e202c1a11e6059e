"""What the MCAP and ROS bag readers share: describe, TF frame listing, the decode loop, progress.

A container log (a ROS 1 bag, a rosbag2 bag, an MCAP file) indexes its messages by topic.
:class:`ContainerReader` implements the :class:`~gridmap_cli.readers.base.LogReader`
interface once on top of a :class:`Container`, which knows one storage: its topics with
types and counts, its time span, and its raw messages in log-time order, each with the
function that decodes it. The readers only open the right container.

Damage inside the messages stops the read: the messages before it are yielded and a
warning in ``read_stats.warnings`` says after which message it stopped. A log damaged before
its first channel or connection record is refused as truncated.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Protocol

from gridmap_cli.core.records import LogEvent, Scan, TransformStamped
from gridmap_cli.errors import InputError, excerpt
from gridmap_cli.readers import topic_choice as tc
from gridmap_cli.readers.base import (
    LogInfo,
    ReaderBase,
    ReadOptions,
    ReadPlan,
    ReadProgress,
    ReadStats,
    TopicInfo,
)
from gridmap_cli.readers.message_types import TF_TYPES, is_static_topic
from gridmap_cli.readers.ros_messages import convert

#: How many messages of each non-static TF topic ``describe()`` reads to list frames.
DESCRIBE_TF_MESSAGES = 50
#: What ``describe()`` says when a log holds no TF and no odometry.
NO_POSE_HINT = "none in the log (use a trajectory or --pose-source fixed)"

_UNBOUNDED = 1 << 62


Decoder = Callable[[bytes], Any]
"""A connection's decoder: raw message bytes to the message (its fields by name)."""


RawConverter = Callable[[bytes, str, str], list[LogEvent]]
"""gridmap's own decoder of a hot message type: raw bytes, topic, where -> its records.

It gives exactly what :func:`~gridmap_cli.readers.ros_messages.convert` gives for the
library's decoding of the same bytes, and raises on anything it cannot read so (the read
then decodes that message with the library: its error, or its value, is the reference),
including a transform ``convert`` would refuse
(:func:`~gridmap_cli.readers.ros_messages.refused_pose`): a whole read takes its records
as they are.
"""


class MessageStream(NamedTuple):
    """One connection or channel of a container: its topic, normalized type, and decoder.

    ``raw``, when the container knows the connection's definition to be a standard one, is
    gridmap's own converter for it (see :data:`RawConverter`); a read uses it first.
    """

    topic: str
    msgtype: str
    decode: Decoder
    raw: RawConverter | None = None


class Container(Protocol):
    """One opened storage of a container log (see the module docstring).

    ``notes`` says what is odd about it (a repaired index, a missing summary); they go to
    ``describe()``'s notes and to the read's warnings.
    """

    notes: list[str]

    def topics(self) -> list[TopicInfo]:
        """Every topic once (first connection's type, normalized), counts summed."""
        ...

    def span(self) -> tuple[int, int] | None:
        """Log times of the first and last message, or None when it holds none."""
        ...

    def messages(self, topics: Collection[str], window: tuple[int, int] | None = None
                 ) -> Iterator[tuple[MessageStream, bytes]]:
        """Raw messages of ``topics`` in log-time order; raises where the file is damaged.

        ``window``: only log times in ``[start, end)``.
        """
        ...

    def damage(self) -> str | None:
        """Where the file is known to be damaged or truncated (from opening it), or None."""
        ...

    def close(self) -> None:
        """Release the files."""
        ...


LIBRARY_MESSAGE_CHARS = 120
"""Characters of a library's own message quoted (more than of a value: it explains)."""


def describe_err(err: BaseException) -> str:
    """A library's exception as one short line (its type when it says nothing useful)."""
    text = str(err).strip()
    if isinstance(err, AssertionError) or not text:
        return f"{type(err).__name__} inside the library (the file looks damaged)"
    return excerpt(text, LIBRARY_MESSAGE_CHARS)


class ContainerReader(ReaderBase):
    """A container log read through a :class:`Container`; subclasses open the container."""

    format_name: ClassVar[str] = ""

    def __init__(self, path: Path, options: ReadOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or ReadOptions()
        self.read_stats = ReadStats()
        self._name = self.path.name
        self._done = 0
        self._total: int | None = None
        self._read_plan = ReadPlan()
        self._info: LogInfo | None = None  # describe()'s, made once
        # Messages describe() decoded, by (topic, number in the topic): a read takes them
        # instead of decoding them again.
        self._peeked: dict[tuple[str, int], Any] = {}
        self._container: Container | None = self._open_container()

    def _open_container(self) -> Container:
        raise NotImplementedError

    def close(self) -> None:
        """Close the container's files."""
        container, self._container = self._container, None
        if container is not None:
            try:
                container.close()
            except Exception as err:
                self.read_stats.warnings.append(f"{self._name}: error while closing: {err}")

    def _opened(self) -> Container:
        if self._container is None:
            raise InputError(f"{self.path}: the reader is closed")
        return self._container

    # -- the LogReader interface ------------------------------------------------------------

    def events(self, plan: ReadPlan | None = None) -> Iterator[LogEvent]:
        """Yield scans, transforms and pose samples in log-time order.

        ``plan`` chooses the pose topics (no odometry for a TF build).
        """
        self._read_plan = plan or ReadPlan()  # now: progress() may be asked before the read
        return self._events()

    def _events(self) -> Iterator[LogEvent]:
        container = self._opened()
        plan = self._plan()
        self.read_stats.warnings.extend(f"{self._name}: {note}" for note in plan.notes)
        self.read_stats.warnings.extend(f"{self._name}: {note}" for note in container.notes)
        topics = set(plan.all_topics)
        window = self.options.log_window_ns
        if window is None:
            self._done, self._total = 0, self._count(topics)
            yield from self._records_all(topics, reuse=True)
            return
        # One time window of the log (a parallel build's part): its messages, and before
        # them every static transform of the whole log (they hold at all times).
        static = {topic for topic in topics if is_static_topic(topic)}
        self._done, self._total = 0, None
        yield from self._records_all(static, reuse=True)
        yield from self._records_all(topics - static, window=window)

    def progress(self) -> ReadProgress:
        """Messages visited by :meth:`events` so far, of those it will visit (the index's)."""
        if self._total is None:
            try:
                self._total = self._count(set(self._plan().all_topics))
            except InputError:
                return ReadProgress(self._done, None, "messages")
        return ReadProgress(self._done, max(self._total, self._done), "messages")

    def span(self) -> tuple[int, int] | None:
        """Log times of the first and last message, from the index alone (no peek).

        What planning a parallel build needs of each log: :meth:`describe` also decodes
        the first messages, 20-35 ms a log, in the build's own process before any part
        starts.
        """
        return self._opened().span()

    def describe(self) -> LogInfo:
        """Topics, time span, TF edges, candidate scan/pose topics, the first scan's frame.

        From the index, and one peek at the first messages (every static transform, the
        first :data:`DESCRIBE_TF_MESSAGES` of each other TF topic, the first scan), made
        once: a second call returns the same description.
        """
        if self._info is None:
            self._info = self._describe()
        return self._info

    def _describe(self) -> LogInfo:
        container = self._opened()
        topics = container.topics()
        types = {t.name: t.msgtype for t in topics}
        counts = {t.name: t.count for t in topics}
        info = LogInfo(path=self.path, format=self.format_name)
        info.topics = sorted(topics, key=lambda t: t.name)
        info.start_ns, info.end_ns = container.span() or (None, None)
        info.notes.extend(container.notes)
        if damage := container.damage():
            info.notes.append(damage)
        info.scan_topics = tc.scan_topics_of(types)
        self._peek(info, types, counts)
        info.frames = [f"{p} -> {c}" + (" (static)" if s else "") for p, c, s in info.tf_edges]
        auto = tc.auto_pose_topic(types)
        info.pose_topics = sorted(tc.pose_topics_of(types), key=lambda t: t != auto)
        sources = (["tf"] if info.tf_edges else []) + ([f"odometry {auto}"] if auto else [])
        info.pose_sources_available = " + ".join(sources) or NO_POSE_HINT
        if len(tc.odom_topics_of(types)) > 1:
            info.notes.append("several odometry topics: choose one with --odom-topic")
        if len(info.scan_topics) > 1:
            info.notes.append("several scan topics: choose with --scan-topic")
        return info

    # -- shared -----------------------------------------------------------------------------

    def _plan(self) -> tc.TopicPlan:
        """The topics :meth:`events` decodes; a log damaged before any topic is truncated."""
        container = self._opened()
        types = {t.name: t.msgtype for t in container.topics()}
        damage = container.damage()
        if not types and damage:
            raise InputError(f"{self.path}: {damage}, before any channel or topic")
        try:
            return tc.select_topics(self._name, types, self.options, self._read_plan)
        except InputError as err:
            if damage:
                raise InputError(f"{err} ({damage}: topics after it are unknown)") from err
            raise

    def _count(self, topics: set[str]) -> int:
        """How many messages a read of ``topics`` visits, from the index or summary."""
        return sum(t.count for t in self._opened().topics() if t.name in topics)

    def _decoded(
        self, topics: set[str], limits: dict[str, int]
    ) -> Iterator[list[LogEvent]]:
        """A peek: each message's records in log order, errors wrapped.

        ``limits`` caps the messages of each topic (the peek stops when all are reached).
        A message its stream's raw converter reads gives its records as in a read (the
        library then never decodes that type: rosbags generates a type's deserialiser at
        its first message, 20-30 ms a type); any other is decoded by the library and kept:
        a whole read (:meth:`_records_all` with ``reuse``, from each topic's first message,
        so that the numbers match) takes it instead of decoding it again.
        """
        if not topics:
            return
        messages = self._opened().messages(topics, None)
        counters: dict[str, int] = {}
        last = "the first message"
        while True:
            try:
                stream, raw = next(messages)
            except StopIteration:
                return
            except Exception as err:  # the library's, on a damaged file
                self.read_stats.warnings.append(
                    f"{self._name}: stopped reading after {last}: {describe_err(err)}"
                )
                return
            topic = stream.topic
            index = counters[topic] = counters.get(topic, 0) + 1
            last = f"{topic} message {index}"
            if index <= limits.get(topic, _UNBOUNDED):
                where = f"{self._name}: {last}"
                records = None
                if stream.raw is not None:
                    try:
                        records = stream.raw(raw, topic, where)
                    except Exception:  # anything odd: the library decodes it (its error)
                        records = None
                if records is not None:
                    yield records
                elif (msg := self._library_decode(stream, raw, where)) is not None:
                    self._peeked[(topic, index)] = msg
                    yield convert(stream.msgtype, msg, topic, where)
            if all(counters.get(t, 0) >= n for t, n in limits.items()):
                return

    def _records_all(
        self, topics: set[str], window: tuple[int, int] | None = None, reuse: bool = False,
    ) -> Iterator[LogEvent]:
        """``records(self, self._decoded(topics, counted=True, ...))`` of a whole read, fused.

        The same records, names, counts and errors in one loop (it runs for every message
        of a build): a message its stream's raw converter reads gives its records as they
        are (the converter declines any that :func:`convert` would refuse); any other is
        decoded by the library and converted. ``reuse``: the messages a peek decoded are
        taken instead of decoding them again.
        """
        if not topics:
            return
        peeked = self._peeked if reuse else {}
        messages = self._opened().messages(topics, window)
        counters: dict[str, int] = {}
        name, stats = self._name, self.read_stats
        topic, index = "", 0
        while True:
            try:
                stream, raw = next(messages)
            except StopIteration:
                return
            except Exception as err:  # the library's, on a damaged file
                last = f"{topic} message {index}" if index else "the first message"
                stats.warnings.append(f"{name}: stopped reading after {last}: {describe_err(err)}")
                return
            self._done += 1
            topic = stream.topic
            index = counters[topic] = counters.get(topic, 0) + 1
            where = f"{name}: {topic} message {index}"
            msg = peeked.pop((topic, index), None) if peeked else None
            if msg is None:
                converter = stream.raw
                if converter is not None:
                    try:
                        converted = converter(raw, topic, where)
                    except Exception:  # anything odd: the library decodes it (its error)
                        pass
                    else:
                        stats.records += len(converted)
                        yield from converted
                        continue
                msg = self._library_decode(stream, raw, where)
                if msg is None:
                    continue
            try:
                converted = convert(stream.msgtype, msg, topic, where)
            except InputError as err:
                self.skip_or_raise(err)
                continue
            stats.records += len(converted)
            yield from converted

    def _library_decode(self, stream: MessageStream, raw: bytes, where: str) -> Any:
        """One message decoded by the library; ``None`` when ``--skip-bad`` skips it."""
        try:
            return stream.decode(raw)
        except Exception as err:
            self.skip_or_raise(InputError(
                f"{where}: cannot decode {stream.msgtype}: {describe_err(err)}"
            ))
            return None

    def _peek(self, info: LogInfo, types: dict[str, str], counts: dict[str, int]) -> None:
        """Fill ``info.tf_edges``/``frames`` and the first scan's frame from one peek.

        The peek reads every static TF message, the first few of each non-static TF topic
        and the first message of each scan topic a read would take; its warnings and bad
        records are not the read's (the read meets them again).
        """
        tf_topics = [t for t, m in types.items() if m in TF_TYPES]
        limits = {}
        for topic in tf_topics:
            count = counts.get(topic) or _UNBOUNDED
            limits[topic] = count if is_static_topic(topic) else min(count, DESCRIBE_TF_MESSAGES)
        scan_topics: list[str] = []
        try:
            scan_topics = self._plan().scan_topics
        except InputError as err:  # no scan topic, or several: the read would stop there
            info.first_scan_problem = str(err)
        for topic in scan_topics:
            limits[topic] = 1
        edges: dict[tuple[str, str], bool] = {}
        warnings, bad = list(self.read_stats.warnings), self.read_stats.skipped_bad
        try:
            for records in self._decoded(set(limits), limits):
                for record in records:
                    if isinstance(record, TransformStamped):
                        key = (record.parent, record.child)
                        edges[key] = edges.get(key, False) or record.static
                    elif isinstance(record, Scan) and info.first_scan_frame is None:
                        info.first_scan_frame = record.frame_id
        except InputError as err:
            info.notes.append(f"TF frames incomplete: {err}")
            if info.first_scan_frame is None and not info.first_scan_problem:
                info.first_scan_problem = str(err)
        finally:
            self.read_stats.warnings[:] = warnings
            self.read_stats.skipped_bad = bad
        if scan_topics and info.first_scan_frame is None and not info.first_scan_problem:
            info.first_scan_frame = ""  # as a read finding no scan
        info.tf_edges = [(p, c, s) for (p, c), s in edges.items()]
