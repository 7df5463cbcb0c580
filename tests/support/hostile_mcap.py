"""Hostile MCAP files, written byte by byte (so that every length and declared size can lie):
zip bombs in zstd and lz4 chunks, huge declared sizes, records longer than their file, files cut
short, odd topics (long, NUL, unicode, colliding once sanitised) and odd payloads (deep JSON, not
JSON, the wrong schema). `cases(seed, count)` is a seeded sample of them, each a few KB at most
on disk (the bombs expand to up to 1 GiB)."""

from __future__ import annotations

import functools
import json
import random
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import lz4.frame
import zstandard

from velkin.recording.mcap_reader import FREE_EXPANSION_BYTES

MAGIC = b"\x89MCAP0\r\n"
GIB = 1 << 30
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, METADATA, ATTACHMENT, DATA_END = (
    0x01,
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
    0x0C,
    0x09,
    0x0F,
)
STAMP_NS = 1_797_606_955_000_000_000


def text(value: str | bytes) -> bytes:
    raw = value.encode("utf-8", "surrogatepass") if isinstance(value, str) else value
    return struct.pack("<I", len(raw)) + raw


def record(opcode: int, body: bytes, *, length: int | None = None) -> bytes:
    """A record; `length` lies about its body's length when given."""
    return struct.pack("<BQ", opcode, len(body) if length is None else length) + body


def header() -> bytes:
    return record(HEADER, text("") + text("hostile"))


def schema(schema_id: int = 1) -> bytes:
    return record(
        SCHEMA, struct.pack("<H", schema_id) + text("any") + text("jsonschema") + text(b"{}")
    )


def channel(channel_id: int, topic: str | bytes, schema_id: int = 1) -> bytes:
    body = struct.pack("<HH", channel_id, schema_id) + text(topic) + text("json")
    return record(CHANNEL, body + struct.pack("<I", 0))


def message(channel_id: int, data: bytes, *, seq: int = 0, length: int | None = None) -> bytes:
    times = struct.pack("<HIQQ", channel_id, seq, STAMP_NS + seq, STAMP_NS + seq)
    return record(MESSAGE, times + data, length=length)


def chunk(
    inner: bytes,
    compression: str = "zstd",
    *,
    declared: int | None = None,
    data: bytes | None = None,
) -> bytes:
    """A chunk of `inner` records; `declared` lies about its uncompressed size, `data` replaces
    the compressed bytes."""
    if data is None:
        if compression == "zstd":
            data = zstandard.ZstdCompressor().compress(inner)
        else:
            data = bytes(lz4.frame.compress(inner)) if compression == "lz4" else inner
    size = len(inner) if declared is None else declared
    body = struct.pack("<QQQI", STAMP_NS, STAMP_NS + 10, size, 0) + text(compression)
    return record(CHUNK, body + struct.pack("<Q", len(data)) + data)


def metadata(name: str, values: dict[str, str]) -> bytes:
    pairs = b"".join(text(k) + text(v) for k, v in values.items())
    return record(METADATA, text(name) + struct.pack("<I", len(pairs)) + pairs)


def finish() -> bytes:
    return (
        record(DATA_END, struct.pack("<I", 0))
        + record(FOOTER, struct.pack("<QQI", 0, 0, 0))
        + MAGIC
    )


def mcap(*records: bytes, finished: bool = True) -> bytes:
    return MAGIC + header() + b"".join(records) + (finish() if finished else b"")


def _zeros(compress: Callable[[bytes], bytes], size: int) -> Iterator[bytes]:
    """`size` zero bytes through a streaming compressor, a MiB at a time (never held whole)."""
    block = bytes(1 << 20)
    for _ in range(size // len(block)):
        yield compress(block)
    yield compress(bytes(size % len(block)))


@functools.cache
def zstd_zeros(size: int, prefix: bytes = b"") -> bytes:
    """A zstd frame (its content size not in its header) of `prefix` then zeros, `size` in all."""
    compressor = zstandard.ZstdCompressor(level=3).compressobj()
    parts = [compressor.compress(prefix), *_zeros(compressor.compress, size - len(prefix))]
    return b"".join([*parts, compressor.flush()])


@functools.cache
def lz4_zeros(size: int) -> bytes:
    """An lz4 frame of `size` zero bytes."""
    compressor = lz4.frame.LZ4FrameCompressor()
    parts = [compressor.begin(), *_zeros(compressor.compress, size)]
    return b"".join([*parts, compressor.flush()])


def deep_json(depth: int) -> bytes:
    return b"[" * depth + b"]" * depth


STATE = {
    "seq": 0,
    "stamp_ns": STAMP_NS,
    "sim_time_s": 0.0,
    "epoch": 0,
    "name": ["joint1", "joint2", "joint3"],
    "position": [0.0, 0.0, 0.0],
    "velocity": [0.0, 0.0, 0.0],
    "effort": [0.0, 0.0, 0.0],
}


def valid(topics: list[str | bytes], payloads: list[bytes]) -> bytes:
    """A small finished file: one channel per topic, every payload on each, in one chunk."""
    inner = schema()
    for i, topic in enumerate(topics, start=1):
        inner += channel(i, topic)
    for seq, payload in enumerate(payloads):
        inner += b"".join(message(i, payload, seq=seq) for i in range(1, len(topics) + 1))
    return mcap(chunk(inner))


STATE_BYTES = json.dumps(STATE).encode()
TOPICS: list[str | bytes] = [
    "/rrbot/sim/joint_states",
    "/rrbot/a/b",
    "/rrbot/a.b",
    "/" + "x" * 300,
    "/rrbot/nul\0here",
    "/rrbot/ünïcødé/☃",
    "/../../../etc/passwd",
    "/",
    "",
    '/rrbot/a:b*c?"<>|\\',
]
PAYLOADS = [
    STATE_BYTES,
    deep_json(300_000),
    b"\x00\xff not json",
    b'{"seq": "one", "position": "x"}',
    b"[" * 500 + b"1" + b"]" * 500,
    json.dumps({f"k{i}": i for i in range(11_000)}).encode(),  # beyond MAX_COLUMNS
    b"1e999999",
    b'"' + b"a" * 5000 + b'"',
]


@dataclass(frozen=True)
class Case:
    """One hostile file: its name (what it tries) and bytes."""

    name: str
    data: bytes


def fixed_cases() -> Iterator[Case]:
    """The hostile files every run tries."""
    state = channel(1, "/rrbot/sim/joint_states")
    yield Case("not-mcap", b"2026-12-23 16:00 INFO a log file\n" * 20)
    yield Case("empty", b"")
    yield Case("magic-only", MAGIC)
    yield Case("zstd-bomb-1GiB-chunk", mcap(chunk(b"", declared=GIB, data=zstd_zeros(GIB))))
    huge = struct.pack("<BQ", MESSAGE, GIB + 22) + struct.pack("<HIQQ", 1, 0, STAMP_NS, STAMP_NS)
    yield Case(
        "zstd-1GiB-message",
        mcap(
            schema()
            + chunk(state, "")
            + chunk(b"", declared=GIB + len(huge), data=zstd_zeros(GIB + len(huge), huge))
        ),
    )
    yield Case(
        "lz4-bomb-256MiB", mcap(chunk(b"", "lz4", declared=256 << 20, data=lz4_zeros(256 << 20)))
    )
    yield Case("lz4-lies-small", mcap(chunk(b"", "lz4", declared=100, data=lz4_zeros(64 << 20))))
    yield Case("zstd-lies-small", mcap(chunk(b"", declared=100, data=zstd_zeros(64 << 20))))
    yield Case(
        "declared-2GiB-tiny-data", mcap(chunk(b"", declared=2 * GIB, data=b"\x28\xb5\x2f\xfd"))
    )
    yield Case("record-length-2^63", mcap(record(MESSAGE, b"x" * 30, length=1 << 63)))
    yield Case(
        "record-length-16760904318626955264", mcap(record(CHUNK, b"", length=16760904318626955264))
    )
    yield Case(
        "message-longer-than-chunk",
        mcap(chunk(schema() + state + message(1, b"{}", length=1 << 40))),
    )
    yield Case("unknown-compression", mcap(chunk(state, "brotli", data=b"abc")))
    yield Case(
        "top-level-1GiB-attachment-header",
        mcap(
            record(
                ATTACHMENT,
                b"\x00" * 16 + text("a") + text("b") + struct.pack("<Q", GIB),
            )
        ),
    )
    yield Case(
        "metadata-count-lies",
        mcap(record(METADATA, text("velkin.run") + struct.pack("<I", 1 << 31))),
    )
    within = FREE_EXPANSION_BYTES - (64 << 10)
    states = state + message(1, STATE_BYTES) * (within // len(message(1, STATE_BYTES)))
    yield Case("zstd-states-within-the-caps", mcap(chunk(schema() + states)))
    yield Case("valid-hostile-topics", valid(TOPICS, [STATE_BYTES]))
    yield Case("topic-not-utf8", valid([b"/rrbot/bad-\xff-utf8"], [STATE_BYTES]))
    yield Case(
        "valid-hostile-payloads",
        valid(
            ["/rrbot/sim/joint_states", "/rrbot/controller/reference", "/rrbot/trace/sim/reset"],
            PAYLOADS,
        ),
    )
    yield Case(
        "many-columns",
        valid(["/rrbot/wide"], [json.dumps({f"c{i}": i for i in range(300_000)}).encode()]),
    )
    for name, value in [
        ("robot_flags", "5"),
        ("robot_flags", '{"--robot": 1}'),
        ("robot_flags", '["--robot"]'),
        ("robot_flags", '["--robot", "no-such-robot"]'),
        ("robot_flags", "[" * 100_000),
        ("joints", "[[["),
        ("gains", "[1]"),
        ("gains", '{"kp": "x"}'),
        ("period_s", "nan"),
    ]:
        forged = {"clock": "lockstep", "namespace": "rrbot", name: value}
        body = schema() + state + message(1, STATE_BYTES)
        yield Case(f"forged-{name}-{value[:12]}", mcap(metadata("velkin.run", forged), chunk(body)))
    yield Case(
        "velkin-run-metadata",
        mcap(
            metadata(
                "velkin.run", {"clock": "lockstep", "namespace": "rrbot", "robot_flags": "[[[["}
            ),
            chunk(schema() + state + message(1, STATE_BYTES)),
        ),
    )


def random_case(rng: random.Random, index: int) -> Case:
    """A valid small file cut short, bit-flipped or given random topics and payloads."""
    topics = rng.sample(TOPICS, rng.randint(1, 4))
    payloads = rng.sample(PAYLOADS, rng.randint(1, 3))
    data = bytearray(valid(topics, payloads))
    kind = rng.choice(["cut", "flip", "as-is"])
    if kind == "cut":
        data = data[: rng.randrange(len(data))]
    elif kind == "flip":
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    return Case(f"random-{index}-{kind}", bytes(data))


def cases(seed: int, count: int) -> list[Case]:
    """The fixed hostile files and `count` random ones."""
    rng = random.Random(seed)
    return [*fixed_cases(), *(random_case(rng, i) for i in range(count))]
