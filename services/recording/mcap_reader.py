"""Reading an MCAP file that may be hostile, record by record: each record's declared length is
checked against what is left of the file and against MAX_RECORD_BYTES before it is read, each
chunk's declared size against the caps before it is decompressed, and its decompression stops at
that size. (The mcap library's readers allocate what a file declares: one 33 KB file with a 1 GiB
message took `velkin export` to 7.4 GB; a 65 KB chunk of 2 GiB of zeros kept it busy for minutes.)

What is refused raises BadRecording, a ValueError saying why in one line: the command line prints
it and exits 2. A file that ends before its footer (a killed recorder's) is not refused here: the
reader stops where the file breaks off and says so in `broke_off`; readers that want a finished
file raise Unfinished, with the hint to recover it.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, McapRecord, Message, Metadata, Schema

from velkin.schemas.base import MAX_MESSAGE_BYTES, MAX_REQUEST_BYTES

MAGIC = b"\x89MCAP0\r\n"
#: The largest record (a message, attachment, or chunk, compressed or not) a reader takes: twice
#: the largest Zenoh message velkin sends or receives, which bounds what a recorder writes.
MAX_RECORD_BYTES = 2 * MAX_MESSAGE_BYTES
#: Decompressed bytes a file may hold beyond MAX_EXPANSION times its own size (so that a file of
#: a few KB holds at most about 15,000 joint states). velkin's chunks expand about 5.5 times (17 at
#: most, measured on a Panda demo's recording) and hold 1 MiB; a zip bomb's expand 30,000 times.
FREE_EXPANSION_BYTES = 4 << 20
MAX_EXPANSION = 100
#: The largest message a reader decodes (JSON into Python objects, several times its size): a
#: velkin stream message is a few KB, a traced call at most about 130 KB (rpc traces by size only
#: beyond 64 KB). Larger ones are counted and left out.
MAX_DECODED_BYTES = MAX_REQUEST_BYTES
_RECORD_HEADER = struct.Struct("<BQ")
_MESSAGE_HEADER = struct.Struct("<HIQQ")
_CHUNK_HEADER = struct.Struct("<QQQI")
_PARSERS = {
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read,
    Opcode.ATTACHMENT: Attachment.read,
}


class BadRecording(ValueError):
    """A file velkin will not read as a recording: not MCAP, malformed, or beyond a cap."""


class Unfinished(BadRecording):
    """A recording that breaks off before its end (a killed recorder's)."""

    def __init__(self, path: Path, broke_off: str) -> None:
        super().__init__(
            f"{path} is unfinished ({broke_off}): `velkin record --recover {path} --output "
            "FIXED.mcap` makes a complete file of what it holds"
        )


def _mib(size: int) -> str:
    return f"{size / (1 << 20):.1f} MiB"


class RecordReader:
    """The records of one file in its order, the records inside its chunks in place of each
    chunk, once its magic is checked (BadRecording if it is not MCAP); with `contents=False` only
    the small ones (schemas, channels, metadata: the summary's too), chunks, messages and
    attachments skipped unread."""

    def __init__(self, stream: IO[bytes], name: str, *, contents: bool = True) -> None:
        self.stream, self.name, self.contents = stream, name, contents
        self.size = stream.seek(0, io.SEEK_END)
        stream.seek(0)
        self.finished = False  # its footer was reached
        self.broke_off: str | None = None  # where and why it ends before its footer
        self.expanded = 0  # bytes of decompressed chunks so far
        if stream.read(len(MAGIC)) != MAGIC:
            raise BadRecording(f"{name} is not an MCAP file (it does not begin as one)")

    def refuse(self, offset: int, why: str) -> BadRecording:
        return BadRecording(f"{self.name}: the record at byte {offset} {why}")

    def records(self) -> Iterator[McapRecord]:
        """Each record, the records of each chunk in its place, to the footer or where the file
        breaks off; BadRecording for one beyond the caps or malformed."""
        while not self.finished:
            offset = self.stream.tell()
            head = self.stream.read(_RECORD_HEADER.size)
            if len(head) < _RECORD_HEADER.size:
                self.broke_off = f"it ends at byte {offset} of {self.size}, with no footer"
                return
            opcode, length = _RECORD_HEADER.unpack(head)
            if length > self.size - self.stream.tell():
                self.broke_off = f"it breaks off in the record at byte {offset}"
                return
            yield from self._record(opcode, length, offset)

    def _record(self, opcode: int, length: int, offset: int) -> Iterator[McapRecord]:
        if opcode == Opcode.FOOTER:
            self.finished = True
            return
        wanted = opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA) or (
            self.contents and opcode in (Opcode.CHUNK, Opcode.MESSAGE, Opcode.ATTACHMENT)
        )
        if not wanted:
            self.stream.seek(length, io.SEEK_CUR)
            return
        if length > MAX_RECORD_BYTES:
            raise self.refuse(offset, f"is {_mib(length)}, beyond {_mib(MAX_RECORD_BYTES)}")
        body = self.stream.read(length)
        if opcode == Opcode.CHUNK:
            yield from self._chunk(body, offset)
        else:
            yield self._parse(opcode, memoryview(body), offset)

    def _parse(self, opcode: int, body: memoryview, offset: int) -> McapRecord:
        try:
            if opcode == Opcode.MESSAGE:
                channel_id, sequence, log_time, publish_time = _MESSAGE_HEADER.unpack_from(body)
                data = bytes(body[_MESSAGE_HEADER.size :])
                return Message(channel_id, log_time, data, publish_time, sequence)
            record: McapRecord = _PARSERS[Opcode(opcode)](ReadDataStream(io.BytesIO(body)))
            return record
        except Exception as error:  # whatever a malformed record makes the parser raise
            name = Opcode(opcode).name.lower()
            raise self.refuse(offset, f"is a malformed {name} ({type(error).__name__})") from None

    def _chunk(self, body: bytes, offset: int) -> Iterator[McapRecord]:
        """The schemas, channels and messages of a chunk (its messages in log-time order)."""
        data = self._decompressed(body, offset)
        view, at = memoryview(data), 0
        inner: list[McapRecord] = []
        while at < len(view):
            if len(view) - at < _RECORD_HEADER.size:
                raise self.refuse(offset, "is a chunk whose last record is cut short")
            opcode, length = _RECORD_HEADER.unpack_from(view, at)
            at += _RECORD_HEADER.size
            if length > len(view) - at:
                raise self.refuse(offset, "is a chunk with a record longer than the chunk")
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                inner.append(self._parse(opcode, view[at : at + length], offset))
            at += length
        yield from sorted(inner, key=lambda r: r.log_time if isinstance(r, Message) else -1)

    def _decompressed(self, body: bytes, offset: int) -> bytes:
        """A chunk's records, once its declared size is within the caps."""
        try:
            _, _, size, _ = _CHUNK_HEADER.unpack_from(body)
            (name_length,) = struct.unpack_from("<I", body, _CHUNK_HEADER.size)
            start = _CHUNK_HEADER.size + 4
            compression = body[start : start + name_length].decode()
            (data_length,) = struct.unpack_from("<Q", body, start + name_length)
        except (struct.error, UnicodeDecodeError):
            raise self.refuse(offset, "is a malformed chunk") from None
        data = memoryview(body)[start + name_length + 8 :][:data_length]
        if compression not in ("", "zstd", "lz4"):
            raise self.refuse(offset, f"is a chunk of an unknown compression, {compression!r}")
        budget = FREE_EXPANSION_BYTES + MAX_EXPANSION * self.stream.tell() - self.expanded
        if size > min(MAX_RECORD_BYTES, budget):
            raise self.refuse(
                offset,
                f"is a chunk of {len(data)} bytes declaring {_mib(size)} decompressed: beyond "
                f"{_mib(MAX_RECORD_BYTES)} a chunk, or {MAX_EXPANSION} times the file's size",
            )
        self.expanded += size
        records = _decompress(compression, data, size)
        if records is None:
            what = f"{compression} data" if compression else "data"
            raise self.refuse(
                offset, f"is a chunk whose {what} is not the {size} bytes it declares"
            )
        return records


def _decompress(compression: str, data: memoryview, size: int) -> bytes | None:
    """The `size` bytes a chunk's data decompresses to, reading no further than one byte
    beyond; None when it holds another number of bytes, is not what it says, or is of an
    unknown compression."""
    try:
        if compression == "":
            out = bytes(data)
        elif compression == "zstd":
            reader = zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True)
            parts, got = [], 0
            while got <= size and (part := reader.read(size + 1 - got)):
                parts.append(part)
                got += len(part)
            out = b"".join(parts)
        elif compression == "lz4":
            out = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data), max_length=size + 1)
        else:
            return None  # refused before: here for the type checker
    except (zstandard.ZstdError, RuntimeError, ValueError):
        return None
    return out if len(out) == size else None
