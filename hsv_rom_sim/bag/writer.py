"""A rosbag2-style MCAP bag writer (the layout and records of rosbag2_storage_mcap, Jazzy).

``BagWriter(directory)`` creates ``directory/metadata.yaml`` and ``directory/<name>_0.mcap``
(profile ``ros2``, schemas ``ros2msg``, channels ``cdr`` with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, chunked, indexed, a ``rosbag2`` metadata record and a summary).

Crash safety: schemas and channels go to the file, outside chunks, as soon as a topic is added;
a chunk is closed and written when it reaches ``chunk_size`` bytes or has been open for
``flush_period_s`` (checked on every write and, with ``flush_thread``, by a background timer),
then fsync'd. A killed writer therefore loses at most the last ``flush_period_s`` of messages;
``hsv_rom_sim.bag.recover`` (or ``analyze recover``) turns such a file into a finished one.

Write errors (ENOSPC, EIO, EFBIG ...) raise ``BagWriteError`` (an OSError with the errno); the
file is cut back to its last complete record, further writes are refused, and ``close()`` still
finishes the file with everything written before the error.

Thread-safe: ``write`` may be called from a recording thread while another thread closes.
"""
from __future__ import annotations

import errno as _errno
import os
import threading
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from . import _mcap as M
from .qos import normalize_qos, qos_yaml
from .schemas import SchemaError, get_message_class, normalize_type_name, schema_text
from .schemas import type_hash as _type_hash

__all__ = ["BagWriter", "BagWriteError", "DEFAULT_CHUNK_SIZE", "COMPRESSION_PRESETS"]

DEFAULT_CHUNK_SIZE = 768 * 1024
#: rosbag2's MCAP storage presets map to (codec, level).
COMPRESSION_PRESETS = {None: (None, None), "none": (None, None), "": (None, None), "lz4": ("lz4", None),
                       "zstd": ("zstd", None), "zstd_fast": ("zstd", 1), "zstd_small": ("zstd", 19)}
METADATA_VERSION = 9


class BagWriteError(OSError):
    """Writing the bag failed (disk full, I/O error ...); ``errno`` and ``filename`` say which."""


@dataclass
class _Topic:
    name: str
    msg_type: str
    channel_id: int
    schema_id: int
    cls: type | None
    qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


@dataclass
class WriterStats:
    """Counters of a writer; ``durable_*`` count what is on disk and fsync'd."""

    messages_written: int = 0
    messages_durable: int = 0
    chunks_written: int = 0
    bytes_durable: int = 0
    last_durable_log_time_ns: int | None = None
    messages_dropped: int = 0
    flush_times_s: list[float] = field(default_factory=list)


class BagWriter:
    """Write ROS 2 messages into a rosbag2-style MCAP bag directory.

    Parameters
    - directory: the bag directory to create (must not exist, or be empty).
    - chunk_size: bytes of records after which a chunk is closed (rosbag2 default 768 KiB).
    - flush_period_s: a chunk open this long is closed, written and fsync'd (> 0 s).
    - compression: None, 'lz4', 'zstd', 'zstd_fast' or 'zstd_small' (chunk compression).
    - name: file stem (default: the directory's name) -> ``<name>_0.mcap``.
    - fsync: fsync after each chunk and at close (default True).
    - flush_thread: run a timer that closes a due chunk even when no write comes (default True).
    - schema_source: 'auto' | 'files' | 'introspect', see ``schemas.schema_text``.
    - custom_data: str -> str written to metadata.yaml ``custom_data``.
    """

    def __init__(self, directory: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = 1.0, compression: str | None = None, name: str | None = None,
                 fsync: bool = True, flush_thread: bool = True, schema_source: str = "auto",
                 custom_data: dict[str, str] | None = None) -> None:
        if not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive int (bytes), got {chunk_size!r}")
        if not (flush_period_s > 0):
            raise ValueError(f"flush_period_s must be > 0 s, got {flush_period_s!r}")
        if compression not in COMPRESSION_PRESETS:
            raise ValueError(f"compression must be one of {[k for k in COMPRESSION_PRESETS if k]} or None, "
                             f"got {compression!r}")
        codec, level = COMPRESSION_PRESETS[compression]
        self._compress = M.compressor(codec, level) if codec else None
        self._codec = codec or ""
        self.directory = Path(directory)
        if self.directory.exists():
            if not self.directory.is_dir() or any(self.directory.iterdir()):
                raise FileExistsError(_errno.EEXIST, "bag directory exists and is not empty", str(self.directory))
        self.directory.mkdir(parents=True, exist_ok=True)
        stem = name or self.directory.name or "bag"
        self.path = self.directory / f"{stem}_0.mcap"
        self.metadata_path = self.directory / "metadata.yaml"
        self.chunk_size = chunk_size
        self.flush_period_s = float(flush_period_s)
        self._fsync = bool(fsync)
        self._schema_source = schema_source
        self.custom_data = dict(custom_data or {})
        self.stats = WriterStats()
        self.error: BagWriteError | None = None
        self._lock = threading.RLock()
        self._closed = False
        self._topics: dict[str, _Topic] = {}
        self._channel_meta: dict[int, tuple[int, int, str, dict[str, str]]] = {}
        self._recounted = False
        self._schemas: dict[str, tuple[int, str, bytes]] = {}   # type -> (id, name, data)
        self._chunk_index: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._write = os.write           # test seam for injected I/O errors
        self._thread: threading.Thread | None = None
        self._reset_chunk()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._offset = 0
        self._durable_offset = 0
        try:
            self._emit(M.MAGIC + M.header_record("ros2", "hsv_rom_sim bag writer"))
            self._sync()
            self._fsync_dir()
        except BagWriteError:
            self._closed = True
            os.close(self._fd)
            raise
        self._stop = threading.Event()
        if flush_thread:
            self._thread = threading.Thread(target=BagWriter._flush_loop, name="bag-flush", daemon=True,
                                            args=(weakref.ref(self), self._stop,
                                                  min(0.25, self.flush_period_s / 4)))
            self._thread.start()

    # ------------------------------------------------------------------ public API
    def add_topic(self, name: str, msg_type: Any, qos: Any = None, *, schema: str | None = None,
                  type_hash: str | None = None) -> None:
        """Declare a topic: ``msg_type`` a ROS message class or 'pkg/msg/Type', ``qos`` a dict, an rclpy
        QoSProfile, a list of them, or rosbag2 YAML text (offered_qos_profiles). ``schema`` gives the
        ros2msg text (needed for a type not importable here, then only bytes can be written);
        ``type_hash`` overrides the RIHS01 hash found in the installed type description."""
        with self._lock:
            self._check_open()
            if not isinstance(name, str) or not name:
                raise ValueError(f"topic name must be a non-empty string, got {name!r}")
            full = normalize_type_name(msg_type)
            if name in self._topics:
                if self._topics[name].msg_type != full:
                    raise ValueError(f"topic {name!r} already added with type {self._topics[name].msg_type}")
                return
            cls = msg_type if isinstance(msg_type, type) else None
            if cls is None:
                try:
                    cls = get_message_class(full)
                except SchemaError:
                    if schema is None:
                        raise
            profiles = normalize_qos(qos)
            thash = type_hash if type_hash is not None else (_type_hash(full) if cls is not None else "")
            records = b""
            if full not in self._schemas:
                text = schema if schema is not None else schema_text(full, self._schema_source)
                sid = len(self._schemas) + 1
                self._schemas[full] = (sid, full, text.encode("utf-8"))
                records += M.schema_record(sid, full, "ros2msg", text.encode("utf-8"))
            sid = self._schemas[full][0]
            cid = len(self._topics) + 1
            meta = {"offered_qos_profiles": qos_yaml(profiles), "topic_type_hash": thash}
            records += M.channel_record(cid, sid, name, "cdr", meta)
            self._channel_meta[cid] = (cid, sid, name, meta)
            # definitions go to the data section at once (outside chunks): a crash keeps them.
            # An open chunk is written first so the file stays in order.
            self._finalize_chunk()
            self._emit(records)
            self._sync()
            self._topics[name] = _Topic(name, full, cid, sid, cls, profiles, thash)

    def topics(self) -> dict[str, str]:
        """Topic name -> type name of the declared topics."""
        return {t.name: t.msg_type for t in self._topics.values()}

    def write(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int = 0) -> None:
        """Add one message (a message object of the topic's type, or its CDR bytes).

        ``log_time_ns`` is the receive/record time (rosbag2 ``log_time``), ``publish_time_ns``
        the send time (defaults to ``log_time_ns``); both integers >= 0 in nanoseconds.
        """
        t = self._topics.get(topic)
        if t is None:
            raise ValueError(f"topic {topic!r} was not added; call add_topic({topic!r}, msg_type) first")
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            if t.cls is None or not isinstance(msg, t.cls):
                raise TypeError(f"topic {topic!r} has type {t.msg_type}, got {type(msg).__module__}."
                                f"{type(msg).__name__}")
            from rclpy.serialization import serialize_message
            data = serialize_message(msg)
        lt = int(log_time_ns)
        pt = lt if publish_time_ns is None else int(publish_time_ns)
        if not (0 <= lt < 2**64 and 0 <= pt < 2**64):
            raise ValueError(f"log_time_ns and publish_time_ns must be in [0, 2**64) ns, got {lt}, {pt}")
        with self._lock:
            if self._closed:
                raise ValueError("write() on a closed BagWriter")
            if self.error is not None:
                self.stats.messages_dropped += 1
                raise BagWriteError(self.error.errno, f"bag writer failed earlier: {self.error.strerror}; "
                                    "message not written", str(self.path)) from self.error
            if self._chunk_messages == 0:
                self._chunk_opened = time.monotonic()
                self._chunk_start = self._chunk_end = lt
            else:
                self._chunk_start = min(self._chunk_start, lt)
                self._chunk_end = max(self._chunk_end, lt)
            self._chunk_idx.setdefault(t.channel_id, []).append((lt, len(self._chunk)))
            self._chunk += M.message_record(t.channel_id, sequence, lt, pt, data)
            self._chunk_messages += 1
            t.count += 1
            self._channel_counts[t.channel_id] = self._channel_counts.get(t.channel_id, 0) + 1
            self._start = lt if self._start is None else min(self._start, lt)
            self._end = lt if self._end is None else max(self._end, lt)
            self.stats.messages_written += 1
            if (len(self._chunk) >= self.chunk_size
                    or time.monotonic() - self._chunk_opened >= self.flush_period_s):
                self._finalize_chunk()

    def flush(self) -> None:
        """Close the open chunk, write it and fsync (raises BagWriteError on an I/O error)."""
        with self._lock:
            self._check_open()
            self._finalize_chunk()

    def poll(self) -> None:
        """Close the open chunk if it is due (open >= flush_period_s); cheap, for idle loops."""
        with self._lock:
            if (not self._closed and self.error is None and self._chunk_messages
                    and time.monotonic() - self._chunk_opened >= self.flush_period_s):
                self._finalize_chunk()

    def close(self) -> None:
        """Finish the file (summary, footer) and write metadata.yaml. Idempotent.

        After an earlier write error the file is finished with what was written before it
        (or left footer-less if even that fails; ``recover`` repairs it) and no error is raised
        again; an error first met here is raised as BagWriteError after the same best effort.
        """
        if self._thread is not None:
            self._stop.set()
            if threading.current_thread() is not self._thread:
                self._thread.join(timeout=5.0)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            failed_before = self.error is not None
            if not failed_before:
                try:
                    self._finalize_chunk()
                except BagWriteError:
                    pass
            finished = False
            for _attempt in range(2):
                try:
                    self._finish_file()
                    finished = True
                    break
                except BagWriteError:
                    self._truncate_to_durable()
            try:
                os.close(self._fd)
            except OSError:
                pass
            try:
                self._write_metadata_yaml(complete=finished)
            except OSError as exc:
                if self.error is None:
                    self.error = BagWriteError(exc.errno, f"cannot write metadata.yaml: {exc.strerror}",
                                               str(self.metadata_path))
            if not failed_before and self.error is not None:
                raise self.error

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort for forgotten writers
        try:
            if not self._closed:
                self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("BagWriter is closed")
        if self.error is not None:
            raise BagWriteError(self.error.errno, f"bag writer failed earlier: {self.error.strerror}",
                                str(self.path)) from self.error

    def _reset_chunk(self) -> None:
        self._chunk = bytearray()
        self._chunk_idx: dict[int, list[tuple[int, int]]] = {}
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_opened = time.monotonic()

    def _emit(self, data: bytes) -> None:
        """Write all of ``data`` at the end of the file; OSError -> BagWriteError (file cut back)."""
        view = memoryview(data)
        try:
            while view:
                n = self._write(self._fd, view)
                if n <= 0:
                    raise OSError(_errno.EIO, "write returned 0 bytes")
                self._offset += n
                view = view[n:]
        except OSError as exc:
            self._fail(exc)

    def _sync(self) -> None:
        if self._fsync:
            try:
                os.fsync(self._fd)
            except OSError as exc:
                self._fail(exc)
        self._durable_offset = self._offset

    def _fsync_dir(self) -> None:
        if not self._fsync:
            return
        try:
            dfd = os.open(self.directory, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass

    def _fail(self, exc: OSError) -> None:
        err = BagWriteError(exc.errno or _errno.EIO, f"writing the bag failed: {exc.strerror or exc}",
                            str(self.path))
        err.__cause__ = exc
        if self.error is None:
            self.error = err
        self._truncate_to_durable()
        raise err

    def _truncate_to_durable(self) -> None:
        try:
            os.ftruncate(self._fd, self._durable_offset)
            os.lseek(self._fd, self._durable_offset, os.SEEK_SET)
            self._offset = self._durable_offset
        except OSError:
            pass

    @staticmethod
    def _flush_loop(ref: "weakref.ref[BagWriter]", stop: threading.Event, wait: float) -> None:
        # holds only a weak reference, so a forgotten writer can still be collected (and closed)
        while not stop.wait(wait):
            w = ref()
            if w is None:
                return
            try:
                w.poll()
            except BagWriteError:
                pass  # kept in w.error; the next write() raises it
            del w

    def _finalize_chunk(self) -> None:
        if self._chunk_messages == 0:
            return
        t0 = time.perf_counter()
        raw = bytes(self._chunk)
        comp = self._compress(raw) if self._compress else raw
        chunk_offset = self._offset
        chunk = M.chunk_record(self._chunk_start, self._chunk_end, raw, self._codec, comp)
        index_offsets = {}
        idx = bytearray()
        pos = chunk_offset + len(chunk)
        for cid, entries in self._chunk_idx.items():
            index_offsets[cid] = pos + len(idx)
            idx += M.message_index_record(cid, entries)
        n_msgs, end = self._chunk_messages, self._chunk_end
        self._emit(chunk + bytes(idx))
        self._sync()
        self._chunk_index.append(M.chunk_index_record(
            self._chunk_start, self._chunk_end, chunk_offset, len(chunk), index_offsets, len(idx),
            self._codec, len(comp), len(raw)))
        self._reset_chunk()
        st = self.stats
        st.messages_durable += n_msgs
        st.chunks_written += 1
        st.bytes_durable = self._durable_offset
        st.last_durable_log_time_ns = end if st.last_durable_log_time_ns is None else max(end, st.last_durable_log_time_ns)
        st.flush_times_s.append(time.perf_counter() - t0)
        if len(st.flush_times_s) > 1000:
            del st.flush_times_s[:500]

    def _durable_counts(self) -> dict[int, int]:
        return dict(self._channel_counts)

    def _bag_info(self, complete: bool = True) -> dict[str, Any]:
        start = self._start or 0
        duration = (self._end - self._start) if self._start is not None else 0
        count = sum(t.count for t in self._topics.values())
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.msg_type, "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": ({**self.custom_data, **({} if complete else {"hsv_rom_sim.incomplete": "true"})}
                            or None),
            "ros_distro": os.environ.get("ROS_DISTRO", "jazzy"),
        }

    def _finish_file(self) -> None:
        if self.error is not None:
            # counts from what is durable only: drop the topics' counts of lost messages
            self._recount_after_error()
        out = bytearray()
        base = self._offset
        out += M.data_end_record(0)
        info = self._bag_info()
        meta_offset = base + len(out)
        meta_rec = M.metadata_record("rosbag2", {
            "serialized_metadata": yaml.safe_dump(info, default_flow_style=False, sort_keys=False),
            "ros_distro": info["ros_distro"]})
        out += meta_rec
        summary_start = base + len(out)
        groups: list[tuple[int, int, int]] = []

        def group(op: int, records: list[bytes]) -> None:
            if not records:
                return
            start = base + len(out)
            for r in records:
                out.extend(r)
            groups.append((op, start, base + len(out) - start))

        group(M.OP_SCHEMA, [M.schema_record(sid, nm, "ros2msg", data) for sid, nm, data in self._schemas.values()])
        group(M.OP_CHANNEL, [M.channel_record(cid, sid, name, "cdr", meta)
                             for (cid, sid, name, meta) in self._channel_meta.values()])
        counts = self._durable_counts()
        group(M.OP_STATISTICS, [M.statistics_record(
            sum(counts.values()), len(self._schemas), len(self._topics), 0, 1, len(self._chunk_index),
            self._start or 0, self._end or 0, counts)])
        group(M.OP_CHUNK_INDEX, list(self._chunk_index))
        group(M.OP_METADATA_INDEX, [M.metadata_index_record(meta_offset, len(meta_rec), "rosbag2")])
        offsets_start = base + len(out)
        for op, start, length in groups:
            out += M.summary_offset_record(op, start, length)
        summary = bytes(out[summary_start - base:])
        out += M.footer_bytes(summary_start, offsets_start, summary)
        self._emit(bytes(out))
        self._sync()

    def _recount_after_error(self) -> None:
        """After a failure, make counts and times describe the durable chunks only."""
        if self._recounted:
            return
        self._recounted = True
        self._reset_chunk()
        # rebuild per-channel counts from the chunk indexes' message index records is not possible
        # without re-reading; re-read the durable part of the file instead.
        try:
            with open(self.path, "rb") as f:
                buf = f.read(self._durable_offset)
            res = M.scan(buf)
        except (OSError, M.McapFormatError):
            return
        counts: dict[int, int] = {}
        start = end = None
        for ref in res.chunks:
            for ch, _s, lt, _p, _d in M.chunk_messages(M.chunk_data(buf, ref)):
                counts[ch] = counts.get(ch, 0) + 1
                start = lt if start is None else min(start, lt)
                end = lt if end is None else max(end, lt)
        self._channel_counts = counts
        self._start, self._end = start, end
        for t in self._topics.values():
            t.count = counts.get(t.channel_id, 0)

    def _write_metadata_yaml(self, complete: bool) -> None:
        if self.error is not None:
            self._recount_after_error()
        text = yaml.safe_dump({"rosbag2_bagfile_information": self._bag_info(complete)},
                              default_flow_style=False, sort_keys=False)
        tmp = self.metadata_path.with_suffix(".yaml.tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            if self._fsync:
                os.fsync(f.fileno())
        os.replace(tmp, self.metadata_path)
        self._fsync_dir()
