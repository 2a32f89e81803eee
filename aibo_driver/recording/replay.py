"""``replay://file.mcap[?speed=1|max|X]``: a recording played back through the Robot API.

``replay://DIR`` (or ``replay://DIR/*.mcap``) plays a segmented recording (see
:mod:`aibo_driver.recording.segments`) as one: its segments in order, a torn last one up to
its tear.

:class:`ReplayRobot` implements every :class:`~aibo_driver.api.RobotAPI` method, so a brain, the
Gymnasium env or ``aibo status`` runs on a recording as on a robot:

* ``speed=1`` (default) or any ``speed=X > 0``: the streams play in real time (X times as fast),
  a player thread handing out each message when its robot time comes; ``advance()`` is refused.
* ``speed=max``: lockstep. Nothing moves until ``advance(dt)``, which hands out every message
  stamped up to the new time, so consumers are deterministic and run as fast as they can.

Commands raise :class:`~aibo_driver.errors.Unsupported` (a replay is read-only), except
``stop()`` and ``estop()``, which are harmless: they do nothing but ``estop()`` still latches
:attr:`ReplayRobot.estop_active` (``release_estop()`` clears it).

:class:`RecordingReader` reads any MCAP file front to back and tolerates a missing end (no
footer, no summary, a half-written last chunk), which is what a killed recorder leaves;
:func:`repair` rewrites such a file with its summary and indexes.
"""

from __future__ import annotations

import dataclasses
import heapq
import io
import json
import logging
import math
import os
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from aibo_driver.base import StreamingRobot
from aibo_driver.clock import RobotClock
from aibo_driver.recording.messages import META_SUFFIX
from aibo_driver.recording.segments import is_complete, is_glob, list_segments, recover, salvage
from aibo_driver.recording.writer import (
    AUDIO_TOPIC,
    CAMERA_JPEG_TOPIC,
    CAMERA_RAW_TOPIC,
    OBSERVATION_TOPIC,
    RECORDING_METADATA,
    SENSORS_TOPIC,
    BadRecording,
    audio_from_message,
    audio_from_records,
    camera_from_message,
    camera_from_records,
    observation_from_message,
    sensors_from_message,
)
from aibo_driver.safety import DEFAULT_EXPIRY
from aibo_driver.types import LinkStats
from aibo_driver.url import RobotUrl, parse_replay_url

__all__ = [
    "RecordedMessage",
    "RecordingReader",
    "ReplayRobot",
    "SegmentedReader",
    "connect",
    "open_recording",
    "repair",
]

log = logging.getLogger(__name__)

_MAGIC = b"\x89MCAP0\r\n"
_NS = 1_000_000_000
_MAX_RECORD = 1 << 30  # no recorder writes a 1 GiB record: a longer length field is corruption
_MAX_CHUNK = 1 << 28  # uncompressed chunk size cap, so a bad header cannot exhaust memory
_REORDER_NS = 2 * _NS  # the recorder writes near time order; 2 s of robot time is ample slack
_DECODE_ERRORS = (McapError, ValueError, struct.error, RuntimeError, zstandard.ZstdError)


# ---------------------------------------------------------------------------- reading


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message of a recording. Times are robot time in nanoseconds."""

    topic: str
    schema: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    channel_metadata: dict[str, str] = field(default_factory=dict)
    channel_id: int = 0
    message_encoding: str = "json"  # the channel's: json, or protobuf (foxglove.* in format 2)

    @classmethod
    def of(cls, record: Message, channel: Channel, schema: Schema | None) -> RecordedMessage:
        """The message of an MCAP ``record`` on ``channel`` (whose schema is ``schema``)."""
        return cls(
            topic=channel.topic,
            schema=schema.name if schema is not None else "",
            log_time=record.log_time,
            publish_time=record.publish_time,
            sequence=record.sequence,
            data=record.data,
            channel_metadata=channel.metadata,
            channel_id=channel.id,
            message_encoding=channel.message_encoding,
        )

    def json(self) -> Any:
        """The decoded JSON payload; :class:`BadRecording` if it is not JSON."""
        try:
            return json.loads(self.data)
        except (ValueError, UnicodeDecodeError) as err:
            raise BadRecording(
                f"{self.topic} message at {self.log_time} ns: bad JSON ({err})"
            ) from None


class RecordingReader:
    """Reads an MCAP file front to back, tolerating a truncated end.

    :meth:`messages` yields every message in file order. Metadata records fill :attr:`metadata`
    as they pass (the recorder writes its own first). After the last message, :attr:`complete`
    says whether the file ended properly (footer and closing magic) and :attr:`truncated`
    whether it ended without them, as a killed recorder leaves it (its last record may be cut
    short: it is ignored). A record that is whole but does not decode raises
    :class:`BadRecording` after every message before it was yielded.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115  (closed by close())
        except OSError as err:
            raise BadRecording(f"cannot open recording {self.path}: {err.strerror}") from None
        self._size = os.fstat(self._file.fileno()).st_size
        if self._file.read(len(_MAGIC)) != _MAGIC:
            self._file.close()
            raise BadRecording(f"{self.path} is not an MCAP file (bad magic)")
        self.metadata: dict[str, dict[str, str]] = {}
        self.complete = False
        self.truncated = False
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._started = False

    def messages(self) -> Iterator[RecordedMessage]:
        """Every message, in the order they are in the file (once per reader)."""
        if self._started:
            raise BadRecording("RecordingReader.messages() reads a file once; open a new reader")
        self._started = True
        for opcode, body in self._records():
            yield from self._parse(opcode, body)

    def _records(self) -> Iterator[tuple[int, bytes]]:
        f = self._file
        while True:
            offset = f.tell()
            head = f.read(9)
            if len(head) < 9:
                self.truncated = True
                log.info("%s ends at byte %d without a footer", self.path, offset)
                return
            opcode, length = struct.unpack("<BQ", head)
            if length > _MAX_RECORD:
                raise BadRecording(f"{self.path}: record at byte {offset} claims {length} bytes")
            if length > self._size - offset - 9:
                self.truncated = True
                log.info("%s: last record (byte %d) was cut short", self.path, offset)
                return
            body = f.read(length)
            yield opcode, body
            if opcode == Opcode.FOOTER:
                self.complete = f.read(len(_MAGIC)) == _MAGIC
                self.truncated = not self.complete
                return

    def _parse(self, opcode: int, body: bytes) -> Iterator[RecordedMessage]:
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                if chunk.uncompressed_size > _MAX_CHUNK:
                    raise BadRecording(f"{self.path}: chunk of {chunk.uncompressed_size} bytes")
                records: list = breakup_chunk(chunk, validate_crc=True)
            elif opcode == Opcode.SCHEMA:
                records = [Schema.read(stream)]
            elif opcode == Opcode.CHANNEL:
                records = [Channel.read(stream)]
            elif opcode == Opcode.MESSAGE:
                records = [Message.read(stream, len(body))]
            elif opcode == Opcode.METADATA:
                meta = Metadata.read(stream)
                self.metadata[meta.name] = dict(meta.metadata)
                return
            else:  # header, indexes, summary, attachments: not needed to play messages
                return
        except _DECODE_ERRORS as err:
            raise BadRecording(f"{self.path}: corrupt {_opname(opcode)} record ({err})") from None
        for record in records:
            if isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Message):
                channel = self._channels.get(record.channel_id)
                if channel is None:
                    raise BadRecording(
                        f"{self.path}: message on unknown channel {record.channel_id}"
                    )
                yield RecordedMessage.of(record, channel, self._schemas.get(channel.schema_id))

    def channel(self, channel_id: int) -> tuple[Channel, Schema | None]:
        """The channel (and its schema) of a message already read."""
        channel = self._channels[channel_id]
        return channel, self._schemas.get(channel.schema_id)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RecordingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def repair(source: str | os.PathLike[str], target: str | os.PathLike[str]) -> int:
    """Copy every readable message of ``source`` (say, a killed recorder's file) to ``target``
    with a footer, summary and indexes, so that seeking readers such as Foxglove open it at
    once. Returns the number of messages copied. The ``mcap`` package reads and writes it:
    :func:`aibo_driver.recording.segments.recover`, which says what raises."""
    return recover(source, target)


class SegmentedReader:
    """The segments of a recording (see :mod:`aibo_driver.recording.segments`) read one after
    another as one recording: :meth:`messages` as :class:`RecordingReader` gives them. A
    complete segment is read by :class:`RecordingReader`; a torn one (a killed recorder's open
    segment) by the ``mcap`` package's streaming reader up to its tear
    (:func:`~aibo_driver.recording.segments.salvage`), with a warning. :attr:`metadata` is the
    first segment's; :attr:`torn` lists the torn segments once read. Raises
    :class:`BadRecording` as :class:`RecordingReader` does."""

    def __init__(self, paths: list[str]) -> None:
        if not paths:
            raise BadRecording("a segmented recording needs at least one segment")
        self.paths = list(paths)
        self.path = os.path.dirname(self.paths[0])
        self.metadata: dict[str, dict[str, str]] = {}
        self.torn: list[str] = []
        self.complete = False
        self.truncated = False
        self._reader: RecordingReader | None = None
        self._started = False
        self._closed = False
        for path in self.paths:  # refuse what is not MCAP now, as RecordingReader does
            try:
                with open(path, "rb") as f:
                    magic = f.read(len(_MAGIC))
            except OSError as err:
                raise BadRecording(f"cannot open recording {path}: {err.strerror}") from None
            torn_early = len(magic) < len(_MAGIC) and _MAGIC.startswith(magic)
            if magic != _MAGIC and not torn_early:  # (killed as it opened a segment: empty)
                raise BadRecording(f"{path} is not an MCAP file (bad magic)")

    def messages(self) -> Iterator[RecordedMessage]:
        """Every message of every segment, in file order (once per reader)."""
        if self._started:
            raise BadRecording("SegmentedReader.messages() reads once; open a new reader")
        self._started = True
        for path in self.paths:
            if self._closed:
                return
            if is_complete(path):
                source = self._complete(path)
            else:
                self.torn.append(path)
                log.warning(
                    "%s is torn (its recorder was killed): playing it up to its last flushed "
                    "chunk; `aibo record --recover %s` makes it complete",
                    path,
                    path,
                )
                source = self._salvaged(path)
            yield from source
        self.truncated = bool(self.torn)
        self.complete = not self.torn

    def _merge(self, metadata: dict[str, dict[str, str]]) -> None:
        for name, data in metadata.items():
            self.metadata.setdefault(name, data)

    def _complete(self, path: str) -> Iterator[RecordedMessage]:
        self._reader = RecordingReader(path)
        try:
            for msg in self._reader.messages():
                self._merge(self._reader.metadata)
                yield msg
            self._merge(self._reader.metadata)
        finally:
            self._reader.close()
            self._reader = None

    def _salvaged(self, path: str) -> Iterator[RecordedMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in salvage(path):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Metadata):
                self._merge({record.name: dict(record.metadata)})
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise BadRecording(f"{path}: message on unknown channel {record.channel_id}")
                yield RecordedMessage.of(record, channel, schemas.get(channel.schema_id))

    def close(self) -> None:
        self._closed = True
        if self._reader is not None:
            self._reader.close()

    def __enter__(self) -> SegmentedReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_recording(path: str | os.PathLike[str]) -> RecordingReader | SegmentedReader:
    """A reader of ``path``: one MCAP file, a directory of segments or a glob pattern of
    segments (:func:`~aibo_driver.recording.segments.list_segments`). Raises
    :class:`BadRecording` if there is nothing to read."""
    text = os.fspath(path)
    if os.path.isdir(text) or (is_glob(text) and not os.path.exists(text)):
        return SegmentedReader(list_segments(text))
    return RecordingReader(text)


def _opname(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"opcode {opcode:#x}"


class _LogTimeOrder:
    """Messages in file order in, log-time order out, through a heap that holds a window of
    ``window_ns`` of robot time (the recorder's writes are only slightly out of order)."""

    def __init__(self, source: Iterator[RecordedMessage], window_ns: int) -> None:
        self._source = source
        self._window = window_ns
        self._heap: list[tuple[int, int, RecordedMessage]] = []
        self._count = 0
        self._newest = 0
        self.exhausted = False
        self.error: BadRecording | None = None

    def _fill(self) -> None:
        heap = self._heap
        while not self.exhausted and (not heap or self._newest - heap[0][0] < self._window):
            try:
                msg = next(self._source)
            except StopIteration:
                self.exhausted = True
                return
            except BadRecording as err:
                self.exhausted, self.error = True, err
                log.error("replay stops here: %s", err)
                return
            heapq.heappush(heap, (msg.log_time, self._count, msg))
            self._count += 1
            self._newest = max(self._newest, msg.log_time)

    def peek(self) -> RecordedMessage | None:
        self._fill()
        return self._heap[0][2] if self._heap else None

    def pop(self) -> RecordedMessage:
        self._fill()
        return heapq.heappop(self._heap)[2]


# ---------------------------------------------------------------------------- the robot


def connect(
    url: str,
    *,
    expiry: float | None = None,
    on_reconnect: Callable[[int], None] | None = None,
    timeout: float = 5.0,
) -> ReplayRobot:
    """Open ``replay://PATH[?speed=...]`` (called by :func:`aibo_driver.connect`). A replay
    never reconnects, so ``on_reconnect`` is never called; ``timeout`` is not needed."""
    parsed = parse_replay_url(url)
    return ReplayRobot(parsed.path, speed=parsed.speed, url=url, expiry=expiry)


class ReplayRobot(StreamingRobot):
    """A recording behind the Robot API (see the module docstring). Use :func:`connect`.

    Its clock runs at the replay speed from the recording's start; in lockstep (``speed=max``)
    its time is that of the last :meth:`advance`."""

    _read_only = "a replay is read-only (only stop() and estop() are accepted, and they do nothing)"
    _ADVANCE_NEEDS = "advance() needs replay://...?speed=max, not {url}"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        speed: float | None = None,
        url: str | None = None,
        expiry: float | None = None,
    ) -> None:
        """Open the recording at ``path`` (an MCAP file, or a directory or glob of segments,
        played as one recording). Raises :class:`BadRecording` if it cannot be read or is not
        an MCAP file."""
        self.path = os.fspath(path)
        text = url or f"replay://{self.path}"
        super().__init__(text, RobotClock(rate=speed or 1.0))
        self.speed = speed  # None: max (lockstep)
        self.lockstep = speed is None
        self._expiry = DEFAULT_EXPIRY if expiry is None else float(expiry)
        self.url = RobotUrl(text, "replay", "", 0, self.lockstep, self._expiry)
        self._reader = open_recording(self.path)
        try:
            self._open()
        except BaseException:
            self._reader.close()
            raise

    def _open(self) -> None:
        self._order = _LogTimeOrder(self._reader.messages(), _REORDER_NS)
        first = self._order.peek()  # reads the recorder's metadata, which precedes any message
        info = self._reader.metadata.get(RECORDING_METADATA, {})
        self.recording = info
        try:
            start_ns = int(info["start_time_ns"])
        except (KeyError, ValueError):  # not made by our Recorder: start at the first message
            start_ns = first.log_time if first is not None else 0
        self._start_ns = start_ns
        self.start_time = start_ns / _NS
        self._recorded_obs: np.ndarray | None = None
        self._meta: dict[str, RecordedMessage] = {}  # format 2: a frame's companion, by topic
        self._deliver_lock = threading.Lock()
        self._estop = False
        self._bytes = 0
        self._messages = 0
        self._bad = 0
        self._now_ns = start_ns
        self._deliver_until(start_ns)  # the state the recording started in
        self._t0 = time.monotonic()
        self.clock.add_sample(self._t0, self.start_time, self._t0)
        if not self.lockstep:
            self._spawn("aibo-replay", self._play)
        log.info("replaying %s from %.3f s (%s)", self.path, self.start_time, self._mode())

    def _mode(self) -> str:
        return "max: advance() steps" if self.lockstep else f"speed {self.speed:g}"

    # ------------------------------------------------------------------------ playback

    def _deliver_until(self, ns: int) -> None:
        with self._deliver_lock:
            while True:
                msg = self._order.peek()
                if msg is None or msg.log_time > ns:
                    return
                self._deliver(self._order.pop())

    def _deliver(self, msg: RecordedMessage) -> None:
        self._messages += 1
        self._bytes += len(msg.data)
        topic = msg.topic
        try:
            if topic == SENSORS_TOPIC:
                frame = sensors_from_message(msg.json())
                self._sensors.put(_received(frame))
            elif topic.endswith(META_SUFFIX):
                self._meta[topic] = msg  # its frame follows, at the same log time
            elif topic in (CAMERA_JPEG_TOPIC, CAMERA_RAW_TOPIC):
                if msg.message_encoding == "json":  # format 1
                    frame = camera_from_message(topic, msg.json())
                else:
                    meta = self._companion(msg)
                    frame = camera_from_records(topic, meta, msg.data, msg.log_time)
                self._camera.put(_received(frame))
            elif topic == AUDIO_TOPIC:
                if msg.message_encoding == "json":  # format 1
                    chunk = audio_from_message(msg.json())
                else:
                    chunk = audio_from_records(self._companion(msg), msg.data, msg.log_time)
                self._audio.publish(chunk.robot_time, chunk.samples, chunk.rate)
            elif topic == OBSERVATION_TOPIC:
                self._recorded_obs = observation_from_message(msg.json())
            # anything else (the brain's events) is data for viewers, not a robot stream
        except BadRecording as err:
            self._bad += 1
            if self._bad <= 20:
                log.warning("skipped a recorded message: %s", err)

    def _companion(self, msg: RecordedMessage) -> Any:
        """The decoded ``<topic>/meta`` message written just before ``msg`` (format 2)."""
        meta = self._meta.pop(msg.topic + META_SUFFIX, None)
        if meta is None or meta.log_time != msg.log_time:
            raise BadRecording(f"{msg.topic} at {msg.log_time} ns has no {META_SUFFIX} before it")
        return meta.json()

    def _play(self) -> None:
        """Real time: hand out each message when its (scaled) robot time comes."""
        speed = self.speed or 1.0
        start_ns = self._start_ns
        while not self._closing:
            with self._deliver_lock:
                msg = self._order.peek()
            if msg is None:
                return
            due = self._t0 + (msg.log_time - start_ns) / _NS / speed
            wait = due - time.monotonic()
            if wait > 0:
                self._pause(min(wait, 0.5))
                continue
            with self._deliver_lock:
                self._deliver(self._order.pop())

    @property
    def finished(self) -> bool:
        """Every recorded message has been played."""
        with self._deliver_lock:
            return self._order.peek() is None

    def recorded_observation(self) -> np.ndarray | None:
        """The newest observation vector in the recording up to now (float64, what the robot
        observed live), or None; compare it with :meth:`observe` ``.to_vector(np.float64)``."""
        obs = self._recorded_obs
        return None if obs is None else obs.copy()

    # ------------------------------------------------------------------------ lifecycle

    def _shut_down(self) -> None:
        """Stop playing (the player has stopped) and close the file."""
        with self._deliver_lock:
            self._reader.close()

    @property
    def connected(self) -> bool:
        """Until :meth:`close`."""
        return not self._closing

    def _counters(self) -> LinkStats:
        """Bytes and messages are the recording's JSON payloads."""
        return LinkStats(
            bytes_received=self._bytes,
            messages=self._messages,
            protocol_errors=self._bad,
            kernel_id="replay",
            banner=[f"replay of {self.path}", f"recorded from {self.recording.get('url', '?')}"],
        )

    @property
    def command_expiry(self) -> float:
        """The expiry the URL or :func:`connect` gave (nothing walks in a replay)."""
        return self._expiry

    # ------------------------------------------------------------------------ time

    @property
    def _robot_now(self) -> float:
        """Lockstep replay time (kept in ns, as the recording stamps)."""
        return self._now_ns / _NS

    @_robot_now.setter
    def _robot_now(self, seconds: float) -> None:
        self._now_ns = round(seconds * _NS)

    def _round_trip(self, timeout: float) -> tuple[float, float, float]:
        """A replay has no link: the round trip is 0 s and teaches the clock nothing."""
        now = time.monotonic()
        return now, math.nan, now

    def _step(self, dt: float) -> float:
        """Play every message stamped up to ``dt`` (whole ms, as on a robot) from now."""
        self._now_ns += round(dt * 1000) * 1_000_000
        self._deliver_until(self._now_ns)
        return self._now_ns / _NS

    # ------------------------------------------------------------------------ commands

    def estop(self) -> None:
        """Latches :attr:`estop_active` (nothing to stop in a replay)."""
        self._estop = True

    def release_estop(self) -> None:
        """Clears :attr:`estop_active`."""
        self._estop = False

    @property
    def estop_active(self) -> bool:
        """:meth:`estop` was called (and not released since)."""
        return self._estop


def _received(frame):
    """The frame stamped with the PC time it was played (as the driver stamps live frames)."""
    return dataclasses.replace(frame, received=time.monotonic())
