"""MCAP files: the one writer the edge recorder and the mission-log export use, and a strict reader.

Usage::

    from hallnav.shared import ros2
    from hallnav.shared.mcaplog import McapLog, read_mcap
    with McapLog("run.mcap") as log:
        img = log.ros2_channel("/r1/camera/image/compressed", "sensor_msgs/msg/CompressedImage")
        pred = log.json_channel("/r1/prediction", "hallnav.Prediction", {"type": "object"})
        log.write_ros2(img, t_ns, ros2.types()["sensor_msgs/msg/CompressedImage"](
            header=ros2.header(t_ns, "cam"), format="jpeg", data=jpeg))
        log.write_json(pred, t_ns, {"seq": 1, ...})
    for m in read_mcap("run.mcap"):
        print(m.topic, m.log_time_ns, m.value)

ROS types are serialised as CDR with their ``ros2msg`` definition as the schema, both from
rosbags' ROS 2 Jazzy typestore (hallnav/shared/ros2.py's codec), so Foxglove, ``ros2 bag`` (MCAP
storage) and the ``mcap`` library read them as ROS 2 messages; hallnav's own messages are JSON
with a JSON schema.

Crash safety, chosen: the file is written as ``FILE.part`` and renamed to ``FILE`` only on a clean
close (DESIGN.md: nothing written half), so a ``FILE`` always has its summary and index. Chunks
(LZ4) are finished at least every ``flush_s`` seconds, so after a crash or SIGKILL ``FILE.part``
is still readable up to its last finished chunk: ``read_mcap(..., partial=True)`` (or
``hallnav dataset import-mcap --partial``) reads what is there.

Pure: mcap, hallnav.shared.ros2 (rosbags, numpy) and the standard library; no network.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from hallnav.shared.ros2 import message_definition, serialize, typestore

PART_SUFFIX = ".part"
PROFILE_ROS2 = "ros2"      # the MCAP profile of a file whose ROS channels are ROS 2 CDR
JSON_ENCODING = "json"


class McapFileError(ValueError):
    """An MCAP file that cannot be read or written; the message is one line naming the file."""


class McapLog:
    """An MCAP file being written: channels, messages, metadata; ``close`` renames ``FILE.part`` to ``FILE``.

    Thread-safe (one lock). ``flush_s``: the longest time a message waits in an unfinished chunk.
    """

    def __init__(self, path: str | Path, *, profile: str = PROFILE_ROS2, library: str = "hallnav",
                 flush_s: float = 2.0, chunk_size: int = 1 << 20, overwrite: bool = True) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + PART_SUFFIX)
        if self.path.exists() and (self.path.is_dir() or not overwrite):
            raise McapFileError(f"{self.path}: already exists")
        try:
            self._file: IO[bytes] | None = open(self.part, "wb")
        except OSError as exc:
            raise McapFileError(f"{self.part}: cannot write ({exc.strerror or exc})") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.LZ4)
        self._writer.start(profile=profile, library=library)
        self._lock = threading.Lock()
        self._schemas: dict[tuple[str, str], int] = {}
        self._topics: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.counts: dict[str, int] = {}
        self._channel_topic: dict[int, str] = {}
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.closed = False

    # -- channels ---------------------------------------------------------------------------------------

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding)
        if key not in self._schemas:
            self._schemas[key] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[key]

    def _channel(self, topic: str, encoding: str, schema_id: int, metadata: dict[str, str] | None) -> int:
        with self._lock:
            if topic in self._topics:
                return self._topics[topic]
            cid = self._writer.register_channel(topic=topic, message_encoding=encoding, schema_id=schema_id,
                                                metadata=dict(metadata or {}))
            self._topics[topic] = cid
            self._channel_topic[cid] = topic
            self.counts[topic] = 0
            return cid

    def json_channel(self, topic: str, schema_name: str, schema: dict[str, Any],
                     metadata: dict[str, str] | None = None) -> int:
        """A channel of JSON messages with a JSON schema; the same topic twice gives the same channel."""
        with self._lock:
            sid = self._schema(schema_name, "jsonschema", json.dumps(schema, separators=(",", ":")).encode())
        return self._channel(topic, JSON_ENCODING, sid, metadata)

    def ros2_channel(self, topic: str, msgtype: str, metadata: dict[str, str] | None = None) -> int:
        """A channel of ROS 2 ``msgtype`` (e.g. ``sensor_msgs/msg/LaserScan``) messages in CDR."""
        with self._lock:
            sid = self._schema(msgtype, "ros2msg", message_definition(msgtype).encode())
        return self._channel(topic, "cdr", sid, metadata)

    # -- messages ---------------------------------------------------------------------------------------------

    def write(self, channel: int, t_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        with self._lock:
            if self.closed:
                return
            seq = self._seq.get(channel, 0)
            self._seq[channel] = seq + 1
            self._writer.add_message(channel_id=channel, log_time=int(t_ns), data=bytes(data),
                                     publish_time=int(t_ns if publish_ns is None else publish_ns), sequence=seq)
            self.counts[self._channel_topic[channel]] += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_s:
                self._last_flush = now
                self._writer.flush()   # finishes the chunk: readable after a crash from here on

    def write_json(self, channel: int, t_ns: int, value: Any, publish_ns: int | None = None) -> None:
        self.write(channel, t_ns, json.dumps(_finite(value), separators=(",", ":")).encode(), publish_ns)

    def write_ros2(self, channel: int, t_ns: int, msg: Any, publish_ns: int | None = None) -> None:
        """A rosbags message object (``hallnav.shared.ros2.types()[msgtype](...)``), as CDR."""
        self.write(channel, t_ns, serialize(msg.__msgtype__, msg), publish_ns)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        with self._lock:
            self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def attachment(self, name: str, media_type: str, data: bytes, t_ns: int | None = None) -> None:
        t = time.time_ns() if t_ns is None else int(t_ns)
        with self._lock:
            self._writer.add_attachment(create_time=t, log_time=t, name=name, media_type=media_type, data=data)

    # -- lifecycle ----------------------------------------------------------------------------------------------

    def close(self) -> Path:
        """Write the summary, sync, rename ``FILE.part`` to ``FILE``; returns ``FILE``. Idempotent."""
        with self._lock:
            if self.closed:
                return self.path
            self.closed = True
            assert self._file is not None
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._file = None
            os.replace(self.part, self.path)
        return self.path

    def abort(self) -> None:
        """Stop writing; what was flushed stays in ``FILE.part`` (readable with ``partial=True``)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:
                self._writer.flush()
            except Exception:   # an abort after a failed write: keep what is on disk
                pass
            if self._file is not None:
                self._file.close()
                self._file = None

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: write null for them (the scan's free columns, an unknown latency)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


# -- reading ----------------------------------------------------------------------------------------------------


@dataclass
class McapMessage:
    topic: str
    schema: str            # schema name: a ROS type or hallnav.<Name>
    encoding: str          # "json" or "cdr"
    log_time_ns: int
    data: bytes

    @property
    def value(self) -> Any:
        """The decoded message: a dict for JSON, a rosbags message object for CDR."""
        if self.encoding == JSON_ENCODING:
            return json.loads(self.data)
        if self.encoding == "cdr":
            return typestore().deserialize_cdr(self.data, self.schema)
        raise McapFileError(f"topic {self.topic}: message encoding {self.encoding!r} is not json or cdr")


def _check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except FileNotFoundError:
        raise McapFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise McapFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if head != b"\x89MCAP0\r\n":
        raise McapFileError(f"{path}: not an MCAP file (expected the MCAP magic bytes at its start)")


@dataclass
class McapInfo:
    """What a pass over a file found besides messages: metadata records and attachments, by name."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    complete: bool = False   # the file's end (footer) was reached


def read_mcap(path: str | Path, topics: list[str] | None = None, partial: bool = False,
              info: McapInfo | None = None) -> Iterator[McapMessage]:
    """Every message of ``path`` in file order, in one pass (``info`` collects the metadata and
    attachments met on the way). A file without its end (a crash, or ``FILE.part``) raises
    ``McapFileError`` where it stops, unless ``partial``: then the iteration just ends there."""
    from mcap import records as R
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader

    path = Path(path)
    _check_magic(path)
    wanted = set(topics) if topics is not None else None
    info = info if info is not None else McapInfo()
    schemas: dict[int, R.Schema] = {}
    channels: dict[int, R.Channel] = {}
    n = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, R.Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        raise McapFileError(f"{path}: message on unknown channel {record.channel_id}")
                    if wanted is not None and ch.topic not in wanted:
                        continue
                    n += 1
                    sch = schemas.get(ch.schema_id)
                    yield McapMessage(ch.topic, sch.name if sch else "", ch.message_encoding, record.log_time,
                                      bytes(record.data))
                elif isinstance(record, R.Channel):
                    channels[record.id] = record
                elif isinstance(record, R.Schema):
                    schemas[record.id] = record
                elif isinstance(record, R.Metadata):
                    info.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, R.Attachment):
                    info.attachments[record.name] = bytes(record.data)
                elif isinstance(record, R.Footer):
                    info.complete = True
        except (McapError, EOFError, ValueError, KeyError, struct.error) as exc:  # a cut file raises plain ones too
            if isinstance(exc, McapFileError):
                raise
            if partial:
                return
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise McapFileError(f"{path}: truncated or damaged MCAP file after {n} messages ({why}); "
                                "its writer did not close it") from None


def summary(path: str | Path) -> dict[str, Any]:
    """Topic -> {schema, encoding, count} from the file's summary (a closed file), and its metadata."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    _check_magic(path)
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            s = reader.get_summary()
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except (McapError, EOFError, ValueError) as exc:
            raise McapFileError(f"{path}: damaged MCAP file ({exc})") from None
    if s is None or s.statistics is None:
        raise McapFileError(f"{path}: MCAP file without a summary (its writer did not close it)")
    counts = s.statistics.channel_message_counts
    topics = {}
    for cid, ch in s.channels.items():
        sch = s.schemas.get(ch.schema_id)
        topics[ch.topic] = {"schema": sch.name if sch else "", "encoding": ch.message_encoding,
                            "count": counts.get(cid, 0)}
    return {"topics": topics, "metadata": meta}
