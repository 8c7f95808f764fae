"""Low-level MCAP parsing (spec: mcap.dev/spec): a tolerant scanner for the reader and recovery.
No ROS imports. (Writing goes through the ``mcap`` library, see ``writer.py``.)

The scanner walks the data section record by record and stops cleanly at the first incomplete or
implausible record, so a file whose writer was killed yields every complete record; a chunk cut
short is decompressed as far as its bytes go and its complete messages are offered separately.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Iterator

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
KNOWN_OPS = frozenset(range(0x01, 0x10))

_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG_FIELDS = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")  # message_start_time, message_end_time, uncompressed_size, crc


class McapFormatError(ValueError):
    """Bytes that are not a readable MCAP file (bad magic, header or record)."""


# --------------------------------------------------------------------------------------------
# compression
def _zstd_module():
    try:
        from compression import zstd  # Python >= 3.14
        return zstd
    except ImportError:
        pass
    try:
        from backports import zstd  # type: ignore[no-redef]
        return zstd
    except ImportError:
        pass
    try:
        import zstandard  # type: ignore
        return zstandard
    except ImportError:
        return None


def decompress(name: str, data: bytes, size: int) -> bytes:
    """Decompress a whole chunk; raises McapFormatError on an unknown or failing codec."""
    if name == "":
        return bytes(data)
    try:
        if name == "lz4":
            import lz4.frame
            return lz4.frame.decompress(bytes(data))
        if name == "zstd":
            z = _zstd_module()
            if z is None:
                raise McapFormatError("zstd chunk and no zstd module (backports.zstd or zstandard)")
            if hasattr(z, "ZstdDecompressor") and hasattr(z, "ZstdCompressor") and not hasattr(z, "CompressionParameter"):
                return z.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
            return z.decompress(bytes(data))
    except McapFormatError:
        raise
    except Exception as exc:  # codec errors have library-specific types
        raise McapFormatError(f"cannot decompress {name} chunk: {exc}") from exc
    raise McapFormatError(f"unsupported chunk compression {name!r}")


def decompress_partial(name: str, data: bytes) -> bytes:
    """Decompress as much of a truncated chunk as its bytes allow (may return b'')."""
    if name == "":
        return bytes(data)
    try:
        if name == "lz4":
            import lz4.frame
            return lz4.frame.LZ4FrameDecompressor().decompress(bytes(data))
        if name == "zstd":
            z = _zstd_module()
            if z is None:
                return b""
            if hasattr(z, "ZstdDecompressor") and not hasattr(z, "CompressionParameter"):
                return z.ZstdDecompressor().decompressobj().decompress(bytes(data))
            return z.ZstdDecompressor().decompress(bytes(data))
    except Exception:
        return b""
    return b""


# --------------------------------------------------------------------------------------------
# parsing
class _Cursor:
    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf, pos: int = 0, end: int | None = None):
        self.buf = buf
        self.pos = pos
        self.end = len(buf) if end is None else end

    def take(self, n: int):
        if n < 0 or self.pos + n > self.end:
            raise McapFormatError("record field runs past its record")
        v = self.buf[self.pos:self.pos + n]
        self.pos += n
        return v

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode("utf-8")

    def blob(self) -> bytes:
        return bytes(self.take(self.u32()))

    def str_map(self) -> dict[str, str]:
        n = self.u32()
        sub = _Cursor(self.buf, self.pos, self.pos + n)
        if sub.end > self.end:
            raise McapFormatError("map runs past its record")
        out = {}
        while sub.pos < sub.end:
            k = sub.string()
            out[k] = sub.string()
        self.pos = sub.end
        return out


@dataclass
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkRef:
    """Where a chunk's compressed records lie in the file, and what its header says."""

    offset: int            # start of the chunk record (its opcode byte)
    length: int            # 9 + record length
    start: int
    end: int
    compression: str
    data_offset: int
    compressed_size: int
    uncompressed_size: int
    crc: int
    channels: set[int] | None = None   # from a chunk index, when known


def parse_schema(body) -> SchemaRec:
    c = _Cursor(body)
    return SchemaRec(c.u16(), c.string(), c.string(), c.blob())


def parse_channel(body) -> ChannelRec:
    c = _Cursor(body)
    return ChannelRec(c.u16(), c.u16(), c.string(), c.string(), c.str_map())


def parse_chunk_header(buf, offset: int, length: int, available: int | None = None) -> ChunkRef:
    """Chunk header at ``offset`` (opcode byte). ``available`` bytes may be fewer than the record."""
    end = offset + 9 + length if available is None else min(offset + 9 + length, offset + available)
    c = _Cursor(buf, offset + 9, end)
    start, stop, usize, crc = _CHUNK_HEAD.unpack(c.take(_CHUNK_HEAD.size))
    comp = c.string()
    csize = c.u64()
    return ChunkRef(offset, 9 + length, start, stop, comp, c.pos, csize, usize, crc)


def iter_records(buf, pos: int = 0, end: int | None = None) -> Iterator[tuple[int, int, int]]:
    """(opcode, body_start, body_length) of complete records in buf[pos:end]; stops at a partial one."""
    end = len(buf) if end is None else end
    while pos + 9 <= end:
        op, length = _REC.unpack_from(buf, pos)
        if pos + 9 + length > end:
            return
        yield op, pos + 9, length
        pos += 9 + length


def parse_message(buf, body: int, length: int) -> tuple[int, int, int, int, bytes]:
    """(channel_id, sequence, log_time, publish_time, data) of a message record body."""
    if length < 22:
        raise McapFormatError(f"message record of length {length} < 22")
    ch, seq, lt, pt = _MSG_FIELDS.unpack_from(buf, body)
    return ch, seq, lt, pt, bytes(buf[body + 22:body + length])


@dataclass
class ScanResult:
    """What a front-to-back walk of an MCAP file found."""

    profile: str = ""
    library: str = ""
    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    loose_messages: list[tuple[int, int]] = field(default_factory=list)  # (body offset, length)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    valid_end: int = 0            # end of the last complete record
    file_size: int = 0
    reached_data_end: bool = False
    has_footer: bool = False
    stop_reason: str = ""         # why the walk ended before DataEnd, if it did
    partial_chunk: ChunkRef | None = None
    partial_records: bytes = b""  # decompressed bytes of the partial chunk
    bad_chunks: list[tuple[ChunkRef, str]] = field(default_factory=list)


def read_header(buf) -> tuple[str, str, int]:
    """(profile, library, offset after the header record); raises McapFormatError."""
    if len(buf) < 8 or bytes(buf[:8]) != MAGIC:
        raise McapFormatError("not an MCAP file (bad magic)")
    if len(buf) < 17:
        raise McapFormatError("MCAP file ends inside its header record")
    op, length = _REC.unpack_from(buf, 8)
    if op != OP_HEADER or 17 + length > len(buf):
        raise McapFormatError("MCAP file has no complete header record")
    c = _Cursor(buf, 17, 17 + length)
    return c.string(), c.string(), 17 + length


def scan(buf, decompress_chunks: bool = True) -> ScanResult:
    """Walk the data section of ``buf`` (bytes or mmap) front to back, tolerating truncation.

    With ``decompress_chunks`` every complete chunk is opened so schemas and channels stored
    inside chunks are registered (the writers of the mcap and rosbags libraries put them there);
    chunks that fail to decompress or fail their CRC are listed in ``bad_chunks``.
    """
    res = ScanResult(file_size=len(buf))
    res.profile, res.library, pos = read_header(buf)
    res.valid_end = pos
    n = len(buf)
    while True:
        if pos + 9 > n:
            res.stop_reason = "" if pos == n else f"{n - pos} trailing bytes, not a whole record"
            break
        op, length = _REC.unpack_from(buf, pos)
        if op not in KNOWN_OPS and op < 0x80:
            res.stop_reason = f"invalid opcode 0x{op:02x} at offset {pos}"
            break
        if pos + 9 + length > n:
            res.stop_reason = f"record 0x{op:02x} at offset {pos} cut short ({n - pos - 9} of {length} bytes)"
            if op == OP_CHUNK:
                try:
                    ref = parse_chunk_header(buf, pos, length, available=n - pos)
                    have = bytes(buf[ref.data_offset:n])
                    res.partial_chunk = ref
                    res.partial_records = decompress_partial(ref.compression, have)
                except McapFormatError:
                    pass
            break
        body = pos + 9
        try:
            if op == OP_SCHEMA:
                s = parse_schema(buf[body:body + length])
                res.schemas[s.id] = s
            elif op == OP_CHANNEL:
                ch = parse_channel(buf[body:body + length])
                res.channels[ch.id] = ch
            elif op == OP_MESSAGE:
                res.loose_messages.append((body, length))
            elif op == OP_CHUNK:
                ref = parse_chunk_header(buf, pos, length)
                if decompress_chunks:
                    try:
                        data = chunk_data(buf, ref, validate_crc=True)
                    except McapFormatError as exc:
                        res.bad_chunks.append((ref, str(exc)))
                    else:
                        register_chunk_definitions(data, res.schemas, res.channels)
                        res.chunks.append(ref)
                else:
                    res.chunks.append(ref)
            elif op == OP_METADATA:
                c = _Cursor(buf, body, body + length)
                res.metadata.append((c.string(), c.str_map()))
            elif op == OP_DATA_END:
                res.reached_data_end = True
                res.valid_end = pos + 9 + length
                break
            elif op == OP_FOOTER:
                res.has_footer = True
                res.valid_end = pos + 9 + length
                break
        except McapFormatError as exc:
            res.stop_reason = f"malformed record 0x{op:02x} at offset {pos}: {exc}"
            break
        pos += 9 + length
        res.valid_end = pos
    return res


def chunk_data(buf, ref: ChunkRef, validate_crc: bool = True) -> bytes:
    """The decompressed records of a complete chunk."""
    raw = buf[ref.data_offset:ref.data_offset + ref.compressed_size]
    if len(raw) != ref.compressed_size:
        raise McapFormatError(f"chunk at {ref.offset} is cut short")
    data = decompress(ref.compression, raw, ref.uncompressed_size)
    if len(data) != ref.uncompressed_size:
        raise McapFormatError(f"chunk at {ref.offset}: {len(data)} bytes, header says {ref.uncompressed_size}")
    if validate_crc and ref.crc and zlib.crc32(data) != ref.crc:
        raise McapFormatError(f"chunk at {ref.offset}: CRC mismatch")
    return data


def register_chunk_definitions(data: bytes, schemas: dict, channels: dict) -> None:
    for op, body, length in iter_records(data):
        if op == OP_SCHEMA:
            s = parse_schema(data[body:body + length])
            schemas.setdefault(s.id, s)
        elif op == OP_CHANNEL:
            ch = parse_channel(data[body:body + length])
            channels.setdefault(ch.id, ch)


def chunk_messages(data: bytes) -> list[tuple[int, int, int, int, bytes]]:
    """Messages of decompressed chunk records: (channel, sequence, log_time, publish_time, data)."""
    out = []
    for op, body, length in iter_records(data):
        if op == OP_MESSAGE:
            out.append(parse_message(data, body, length))
    return out


@dataclass
class Summary:
    """The summary section of a finished file."""

    schemas: dict[int, SchemaRec]
    channels: dict[int, ChannelRec]
    chunks: list[ChunkRef]
    statistics: dict | None
    metadata_offsets: list[tuple[int, int, str]]


def read_summary(buf, data_start: int) -> Summary | None:
    """Parse the footer and summary; None when the file has no valid footer or summary."""
    n = len(buf)
    if n < data_start + 37 or bytes(buf[n - 8:]) != MAGIC:
        return None
    fpos = n - 8 - 29
    op, length = _REC.unpack_from(buf, fpos)
    if op != OP_FOOTER or length != 20:
        return None
    summary_start, offset_start, crc = struct.unpack_from("<QQI", buf, fpos + 9)
    if summary_start == 0 or not data_start <= summary_start <= fpos:
        return None
    if crc:
        prefix = bytes(buf[fpos:fpos + 25])
        if zlib.crc32(prefix, zlib.crc32(bytes(buf[summary_start:fpos]))) != crc:
            return None
    schemas: dict[int, SchemaRec] = {}
    channels: dict[int, ChannelRec] = {}
    chunks: list[ChunkRef] = []
    stats = None
    meta: list[tuple[int, int, str]] = []
    try:
        for op, body, length in iter_records(buf, summary_start, fpos):
            b = buf[body:body + length]
            if op == OP_SCHEMA:
                s = parse_schema(b)
                schemas[s.id] = s
            elif op == OP_CHANNEL:
                ch = parse_channel(b)
                channels[ch.id] = ch
            elif op == OP_STATISTICS:
                c = _Cursor(b)
                vals = struct.unpack("<QHIIIIQQ", c.take(42))
                cnt = {}
                m = c.u32()
                for _ in range(m // 10):
                    cid, num = struct.unpack("<HQ", c.take(10))
                    cnt[cid] = num
                stats = dict(zip(("message_count", "schema_count", "channel_count", "attachment_count",
                                  "metadata_count", "chunk_count", "start", "end"), vals))
                stats["channel_counts"] = cnt
            elif op == OP_CHUNK_INDEX:
                c = _Cursor(b)
                start, end, coff, clen = struct.unpack("<QQQQ", c.take(32))
                m = c.u32()
                ids = {struct.unpack("<HQ", c.take(10))[0] for _ in range(m // 10)}
                c.u64()
                comp = c.string()
                csize, usize = struct.unpack("<QQ", c.take(16))
                ref = parse_chunk_header(buf, coff, clen - 9)
                ref.channels = ids if m else None
                if (ref.start, ref.end, ref.compression, ref.compressed_size) != (start, end, comp, csize):
                    return None
                chunks.append(ref)
            elif op == OP_METADATA_INDEX:
                c = _Cursor(b)
                off, ln = c.u64(), c.u64()
                meta.append((off, ln, c.string()))
    except (McapFormatError, struct.error):
        return None
    return Summary(schemas, channels, chunks, stats, meta)


def read_metadata_record(buf, offset: int) -> tuple[str, dict[str, str]]:
    op, length = _REC.unpack_from(buf, offset)
    if op != OP_METADATA:
        raise McapFormatError(f"no metadata record at offset {offset}")
    c = _Cursor(buf, offset + 9, offset + 9 + length)
    return c.string(), c.str_map()
