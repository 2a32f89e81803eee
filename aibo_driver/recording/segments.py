"""Segmented recordings: a directory of complete MCAP files, and the recovery of a torn one.

A recording split into segments (``aibo record --segment-seconds S --segment-bytes B``) is a
directory ``DIR`` holding ``DIR/NAME_0000.mcap``, ``NAME_0001.mcap``, ... (``NAME`` is the
directory's name; the number gives the order) and ``manifest.json``. Each segment is closed, with
its summary and indexes, before the next is opened, so a crash loses at most the open segment, and
that one is readable up to its last flushed chunk. RECORDING.md is the reference.

* :class:`SegmentPolicy`: when to close a segment (no I/O: the Recorder asks it);
* :func:`segment_name`, :func:`list_segments`, :func:`write_manifest`: the layout;
* :func:`is_complete`: does a seeking MCAP reader open a file without repair;
* :func:`salvage` and :func:`recover`: read a torn file with the ``mcap`` package's streaming
  reader up to the tear and rewrite it complete (what ``mcap recover`` does; the Python ``mcap``
  package has no recover helper, so this is its reader and writer put together).
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import json
import logging
import math
import os
import re
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from aibo_driver.errors import BadArgument, InvalidCommand
from aibo_driver.recording.messages import BadRecording

__all__ = [
    "MANIFEST",
    "SegmentPolicy",
    "is_complete",
    "list_segments",
    "parse_size",
    "recover",
    "salvage",
    "segment_name",
    "write_manifest",
]

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
MCAP_MAGIC = b"\x89MCAP0\r\n"
MANIFEST_FORMAT = "aibo.recording.segments"
_SEGMENT = re.compile(r"^(?P<stem>.*)_(?P<index>\d{4,})\.mcap$")
_GLOB = re.compile(r"[*?\[]")
_MIN_SEGMENT_BYTES = 64 * 1024
_MIN_SEGMENT_SECONDS = 0.1
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kmg]?)(?:i?b)?\s*$", re.IGNORECASE)
_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30}
# what a torn record or chunk raises in the mcap package (CRCValidationError is a ValueError)
_TEAR_ERRORS = (McapError, ValueError, struct.error, EOFError, zstandard.ZstdError, RuntimeError)


# ---------------------------------------------------------------------------- policy


@dataclasses.dataclass(frozen=True, slots=True)
class SegmentPolicy:
    """When the open segment is closed and the next opened: once a message is stamped
    ``seconds`` (robot time) or more after the segment's first, or once the segment has ``bytes``
    on disk (a segment may pass it by up to one chunk: the size is known when a chunk is
    flushed). Either bound may be None, not both.

    Raises :class:`~aibo_driver.errors.InvalidCommand` if neither is given, ``seconds`` is not a
    finite number >= 0.1 or ``bytes`` not an int >= 64 KiB."""

    seconds: float | None = None
    bytes: int | None = None

    def __post_init__(self) -> None:
        if self.seconds is None and self.bytes is None:
            raise InvalidCommand("a segment policy needs seconds, bytes or both")
        if self.seconds is not None and not (
            isinstance(self.seconds, int | float)
            and math.isfinite(self.seconds)
            and self.seconds >= _MIN_SEGMENT_SECONDS
        ):
            raise InvalidCommand(
                f"segment seconds must be a finite number >= {_MIN_SEGMENT_SECONDS}: "
                f"{self.seconds!r}"
            )
        if self.bytes is not None and not (
            isinstance(self.bytes, int)
            and not isinstance(self.bytes, bool)
            and self.bytes >= _MIN_SEGMENT_BYTES
        ):
            raise InvalidCommand(f"segment bytes must be an int >= 64 KiB: {self.bytes!r}")

    def due(self, start_ns: int, ns: int, size: int) -> bool:
        """Close the segment that opened at ``start_ns`` (robot ns) and holds ``size`` bytes on
        disk before writing a message stamped ``ns``?"""
        if self.seconds is not None and ns - start_ns >= round(self.seconds * 1e9):
            return True
        return self.bytes is not None and size >= self.bytes


def parse_size(text: str) -> int:
    """``"100M"`` -> 104857600: a byte count with an optional K, M or G (powers of 1024, an
    optional trailing ``B``/``iB``). Raises :class:`~aibo_driver.errors.InvalidCommand`."""
    match = _SIZE.match(text) if isinstance(text, str) else None
    if match is None:
        raise InvalidCommand(f"not a size (e.g. 100M, 512K, 1G, 65536): {text!r}")
    return int(float(match[1]) * _UNITS[match[2].lower()])


# ---------------------------------------------------------------------------- layout


def segment_name(stem: str, index: int) -> str:
    """The file name of segment ``index`` of a recording called ``stem``: ``stem_0007.mcap``."""
    return f"{stem}_{index:04d}.mcap"


def _index(path: str) -> tuple[int, str]:
    match = _SEGMENT.match(os.path.basename(path))
    return (int(match["index"]) if match else -1, os.path.basename(path))


def list_segments(location: str | os.PathLike[str]) -> list[str]:
    """The segments of a recording in order: ``location`` is a directory (its ``*_NNNN.mcap``
    files) or a glob pattern (every ``.mcap`` it matches). Ordered by segment number, then name.
    Raises :class:`BadRecording` if there is none."""
    text = os.fspath(location)
    if os.path.isdir(text):
        found = [os.path.join(text, name) for name in os.listdir(text) if _SEGMENT.match(name)]
        what = f"no segments (NAME_0000.mcap, ...) in the directory {text}"
    else:
        found = [p for p in glob.glob(text) if p.endswith(".mcap") and os.path.isfile(p)]
        what = f"no .mcap file matches {text}"
    if not found:
        raise BadRecording(what)
    return sorted(found, key=_index)


def is_glob(text: str) -> bool:
    """Is ``text`` a glob pattern (``*``, ``?`` or ``[``) rather than a path?"""
    return bool(_GLOB.search(text))


def _temporary(path: str) -> str:
    """A name beside ``path`` for writing it atomically (hidden, ``.tmp``: not a segment)."""
    directory, name = os.path.split(path)
    return os.path.join(directory, f".{name}.{os.getpid()}.{threading.get_ident()}.tmp")


def _atomic_write(path: str, data: bytes) -> None:
    """Write ``path`` so that a reader (or a crash) sees the old file or the new, never half."""
    tmp = _temporary(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_manifest(directory: str, manifest: dict[str, Any]) -> None:
    """Write ``directory/manifest.json`` atomically."""
    data = json.dumps({"format": MANIFEST_FORMAT, "version": 1, **manifest}, indent=1)
    _atomic_write(os.path.join(directory, MANIFEST), data.encode() + b"\n")


def read_manifest(directory: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of a segmented recording, or None if it has none (or not one of ours)."""
    try:
        with open(os.path.join(directory, MANIFEST), "rb") as f:
            manifest = json.load(f)
    except (OSError, ValueError):
        return None
    return manifest if manifest.get("format") == MANIFEST_FORMAT else None


# ---------------------------------------------------------------------------- recovery


def is_complete(path: str | os.PathLike[str]) -> bool:
    """Does a seeking MCAP reader (``mcap.reader.make_reader`` on the file) find its summary?
    False for a torn file (a killed recorder's) or one that is not MCAP."""
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except (OSError, *_TEAR_ERRORS):
        return False


Record = Schema | Channel | Message | Metadata | Attachment


def salvage(path: str | os.PathLike[str]) -> Iterator[Record]:
    """The schemas, channels, messages, metadata and attachments of ``path`` in file order, read
    by the ``mcap`` package's streaming reader (chunk CRCs checked) up to the first record it
    cannot read: for a torn file, its tear (a half-written chunk is dropped whole; a file cut
    inside its opening magic gives nothing). Raises
    :class:`BadRecording` if the file cannot be opened or does not start as an MCAP file."""
    try:
        f = open(path, "rb")  # noqa: SIM115  (closed below)
    except OSError as err:
        raise BadRecording(f"cannot open recording {path}: {err.strerror}") from None
    with f:
        head = f.read(len(MCAP_MAGIC))
        if len(head) < len(MCAP_MAGIC) and MCAP_MAGIC.startswith(head):
            log.info("%s: torn before its header (%d bytes): nothing to read", path, len(head))
            return  # a recorder killed as it opened the file
        f.seek(0)
        records = StreamReader(f, validate_crcs=True).records
        try:
            first = next(records)
        except _TEAR_ERRORS as err:
            reason = str(err) or type(err).__name__
            raise BadRecording(f"{path} is not an MCAP file ({reason})") from None
        except StopIteration:
            return
        if isinstance(first, Record):
            yield first
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except _TEAR_ERRORS as err:
                log.info("%s: read up to byte %d (%s)", path, f.tell(), type(err).__name__)
                return
            if isinstance(record, Record):
                yield record


def recover(source: str | os.PathLike[str], target: str | os.PathLike[str]) -> int:
    """Rewrite ``source`` (say, a killed recorder's open segment) as the complete MCAP file
    ``target``, with summary and indexes: every record :func:`salvage` reads. ``target`` is
    written atomically and may be ``source`` itself. Returns the number of messages kept.
    Raises :class:`BadRecording` if ``source`` is not an MCAP file, and
    :class:`~aibo_driver.errors.BadArgument` if ``target`` cannot be written."""
    target = os.fspath(target)
    tmp = _temporary(target)
    try:
        out = open(tmp, "wb")  # noqa: SIM115  (closed below)
    except OSError as err:
        raise BadArgument(f"cannot write {target}: {err.strerror or err}") from None
    count = 0
    try:
        with out:
            writer = Writer(out)
            writer.start(profile="", library="aibo-imrl recover")
            schemas: dict[int, int] = {}
            channels: dict[int, int] = {}
            pending: dict[int, Channel] = {}
            for record in salvage(source):
                if isinstance(record, Schema):
                    if record.id not in schemas:
                        schemas[record.id] = writer.register_schema(
                            record.name, record.encoding, record.data
                        )
                elif isinstance(record, Channel):
                    pending.setdefault(record.id, record)
                elif isinstance(record, Message):
                    if record.channel_id not in channels:
                        channel = pending.get(record.channel_id)
                        if channel is None:
                            raise BadRecording(
                                f"{source}: message on unknown channel {record.channel_id}"
                            )
                        channels[record.channel_id] = writer.register_channel(
                            channel.topic,
                            channel.message_encoding,
                            schemas.get(channel.schema_id, 0),
                            dict(channel.metadata),
                        )
                    writer.add_message(
                        channels[record.channel_id],
                        record.log_time,
                        record.data,
                        record.publish_time,
                        record.sequence,
                    )
                    count += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time,
                        record.log_time,
                        record.name,
                        record.media_type,
                        record.data,
                    )
            writer.finish()
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return count


def recover_in_place(path: str | os.PathLike[str]) -> tuple[int, str] | None:
    """Recover the torn file ``path`` in place, keeping the torn original as ``path.torn``.
    Returns (messages kept, the original's new name), or None if ``path`` was complete. Raises
    as :func:`recover` does."""
    path = os.fspath(path)
    if is_complete(path):
        return None
    kept = path + ".torn"
    count = recover(path, path + ".recovered")
    os.replace(path, kept)  # the two renames: a crash between them leaves both copies
    os.replace(path + ".recovered", path)
    return count, kept


def holds_recording(directory: str | os.PathLike[str]) -> bool:
    """Does ``directory`` hold segments or a manifest (of a recording it would overwrite)?"""
    try:
        names = os.listdir(directory)
    except OSError:
        return False
    return any(_SEGMENT.match(n) or n == MANIFEST for n in names)


def remove_recording(directory: str | os.PathLike[str]) -> None:
    """Delete the segments and manifest in ``directory`` (nothing else: it may hold more)."""
    for name in os.listdir(directory):
        if _SEGMENT.match(name) or name == MANIFEST:
            os.unlink(os.path.join(directory, name))


def segment_dir_stem(directory: str | os.PathLike[str]) -> str:
    """The NAME of ``NAME_0000.mcap``: the directory's own name (``rec`` for ``runs/rec/``)."""
    return Path(os.path.abspath(directory)).name or "recording"
