"""`velkin export RUN.mcap --csv DIR`: one CSV file per channel of a recording, for a
spreadsheet, pandas or MATLAB.

    velkin export run.mcap --csv out/                                  # every channel
    velkin export run.mcap --csv out/ --channels '*/sim/joint_states' '*/controller/*'

Each message is a row. Its JSON fields are flattened into columns named by their path
(`position.0`, `request.q.1`, `reply.world_from_tool.2.3`); a time in nanoseconds (`stamp_ns`)
becomes seconds (`stamp_s`, written exactly: no float rounding), and every row starts with
`log_time_s`, when the recorder received it. A channel's columns are those of all its messages
(a field a message lacks is left empty). The file is read twice, once for the columns and once
for the rows, so that memory stays flat whatever the recording's size.

A channel's file is its key with dots for slashes (`rrbot.sim.joint_states.csv`); where that is
not a safe file name (a character other than letters, digits, `.`, `_` and `-`, a leading dot,
more than MAX_NAME_BYTES) or two channels would share it, the name is sanitised and bounded and
ends in a short hash of the exact topic. A message that cannot be flattened (nested deeper than
MAX_DEPTH, larger than MAX_DECODED_BYTES, or bringing its channel beyond MAX_COLUMNS) is left out
and counted, per channel, in one line at the end. A file that breaks off (a killed recorder's) is
read as far as it goes, as `velkin record --recover` reads it.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import hashlib
import io
import json
import logging
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

from velkin.process import setup_logging
from velkin.recording.mcap_io import MessageStream, open_private
from velkin.recording.mcap_reader import MAX_DECODED_BYTES

log = logging.getLogger("velkin.export")
NANOSECONDS = "_ns"
MAX_DEPTH = 64  # velkin's messages nest 3 deep
MAX_COLUMNS = 10_000  # of one channel: an arm of 1,000 joints has about 4,000
MAX_NAME_BYTES = 200  # of a file name before its hash and `.csv` (most file systems allow 255)
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


class Unflattened(ValueError):
    """A message nested too deep to be columns."""


def seconds(nanoseconds: int) -> str:
    """An integer count of ns as exact decimal seconds."""
    sign, value = ("-", -nanoseconds) if nanoseconds < 0 else ("", nanoseconds)
    return f"{sign}{value // 1_000_000_000}.{value % 1_000_000_000:09d}"


def flatten(value: Any, prefix: str = "", depth: int = 0) -> Iterator[tuple[str, str]]:
    """(column, text) of every leaf of a JSON value; ns times as seconds. Unflattened beyond
    MAX_DEPTH."""
    if depth > MAX_DEPTH:
        raise Unflattened(f"nested deeper than {MAX_DEPTH}")
    if isinstance(value, dict):
        for key, item in value.items():
            name = f"{prefix}.{key}" if prefix else str(key)
            if name.endswith(NANOSECONDS) and isinstance(item, int) and not isinstance(item, bool):
                yield name[: -len(NANOSECONDS)] + "_s", seconds(item)
            else:
                yield from flatten(item, name, depth + 1)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from flatten(item, f"{prefix}.{i}" if prefix else str(i), depth + 1)
    elif value is None:
        yield prefix or "value", ""
    else:
        yield prefix or "value", _text(value)


def _text(value: str | bool | int | float) -> str:
    """A JSON scalar as JSON writes it (json.dumps, a few times faster)."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int) or math.isfinite(value):
        return repr(value)
    return json.dumps(value)


def _selected(topic: str, patterns: Sequence[str]) -> bool:
    key = topic.lstrip("/")
    return not patterns or any(fnmatch.fnmatch(key, p.lstrip("/")) for p in patterns)


def _hash(topic: str) -> str:
    return hashlib.sha256(topic.encode("utf-8", "surrogatepass")).hexdigest()[:10]


def file_name(topic: str) -> str:
    """The CSV file of a channel: its key with dots for slashes, or, where that is not a safe
    file name, a sanitised, bounded one and a hash of the topic."""
    plain = topic.strip("/").replace("/", ".")
    safe = _UNSAFE.sub("_", plain)[:MAX_NAME_BYTES]
    if safe.startswith(".") or not safe:
        safe = "_" + safe[1:]
    return f"{plain}.csv" if safe == plain and plain else f"{safe}-{_hash(topic)}.csv"


def file_names(topics: Iterable[str]) -> dict[str, str]:
    """Each channel's file, no two the same: those that would share one get the topic's hash."""
    names = {topic: file_name(topic) for topic in topics}
    taken: dict[str, int] = {}
    for name in names.values():
        taken[name] = taken.get(name, 0) + 1
    return {
        t: f"{n.removesuffix('.csv')}-{_hash(t)}.csv" if taken[n] > 1 else n
        for t, n in names.items()
    }


def _fields(data: bytes) -> dict[str, str]:
    """A message's columns, or Unflattened."""
    if len(data) > MAX_DECODED_BYTES:
        raise Unflattened(f"larger than {MAX_DECODED_BYTES} bytes")
    try:
        body = json.loads(data)
    except RecursionError:
        raise Unflattened("nested too deep") from None
    except ValueError:
        body = {"value": data.decode(errors="replace")}
    fields = {}
    for name, text in flatten(body):
        fields[name] = text
        if len(fields) > MAX_COLUMNS:
            raise Unflattened(f"more than {MAX_COLUMNS} columns")
    return fields


class _Export:
    """The two passes over a recording: its channels' columns, then their rows."""

    def __init__(self, recording: Path, patterns: Sequence[str]) -> None:
        self.recording, self.patterns = recording, patterns
        self.columns: dict[str, dict[str, None]] = {}  # ordered sets, in the order fields come
        self.left_out: dict[str, int] = {}
        self.broke_off: str | None = None

    def rows(self) -> Iterator[tuple[str, int, dict[str, str] | None]]:
        """(topic, log time, columns or None where unflattened) of every selected message."""
        stream = MessageStream(self.recording, finished=False)
        for message in stream:  # a chunk at a time
            if _selected(message.topic, self.patterns):
                try:
                    fields: dict[str, str] | None = _fields(message.data)
                except Unflattened:
                    fields = None
                yield message.topic, message.log_time_ns, fields
        self.broke_off = stream.broke_off

    def gather_columns(self) -> None:
        for topic, _, fields in self.rows():
            known = self.columns.setdefault(topic, {})
            if fields is None or len(known) + len(fields.keys() - known) > MAX_COLUMNS:
                self.left_out[topic] = self.left_out.get(topic, 0) + 1
            else:
                known.update(dict.fromkeys(fields))

    def write(self, files: dict[str, Path]) -> None:
        streams: dict[str, TextIO] = {}
        writers: dict[str, Any] = {}
        try:
            for topic, names in self.columns.items():
                private = open_private(files[topic])
                streams[topic] = io.TextIOWrapper(private, encoding="utf-8", newline="")
                writers[topic] = csv.writer(streams[topic])
                writers[topic].writerow(["log_time_s", *names])
            for topic, log_time_ns, fields in self.rows():
                names = self.columns[topic]
                if fields is not None and fields.keys() <= names.keys():  # as the first pass
                    row = [seconds(log_time_ns), *(fields.get(name, "") for name in names)]
                    writers[topic].writerow(row)
        finally:
            for stream in streams.values():
                stream.close()


def export_csv(recording: Path, output_dir: Path, channels: Sequence[str] = ()) -> dict[str, Path]:
    """Write one CSV per selected channel; the file of each topic."""
    export = _Export(recording, channels)
    export.gather_columns()
    output_dir.mkdir(parents=True, exist_ok=True)
    names = file_names(export.columns)
    files = {topic: output_dir / names[topic] for topic in export.columns}
    export.write(files)
    if export.left_out:
        counts = ", ".join(f"{_shown(t)}: {n}" for t, n in sorted(export.left_out.items()))
        log.warning("messages left out (they cannot be flattened into columns): %s", counts)
    if export.broke_off is not None:
        log.warning(
            "%s is unfinished (%s): exported what it holds; `velkin record --recover` makes it "
            "whole",
            recording,
            export.broke_off,
        )
    return files


def _shown(topic: str) -> str:
    """A topic as it can be printed on one line."""
    return topic if topic.isprintable() else repr(topic)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the MCAP file of a run")
    parser.add_argument("--csv", type=Path, required=True, metavar="DIR", help="where the CSVs go")
    parser.add_argument(
        "--channels",
        nargs="+",
        default=[],
        metavar="PATTERN",
        help="only the channels whose key matches one of these (fnmatch: '*/sim/joint_states'); "
        "default: every channel",
    )


def main(args: argparse.Namespace) -> int:
    setup_logging("export")
    if not args.recording.is_file():
        raise FileNotFoundError(f"{args.recording} does not exist")
    files = export_csv(args.recording, args.csv, args.channels)
    if not files:
        log.warning("no channel of %s matches %s", args.recording, args.channels or "*")
        return 1
    for topic, path in sorted(files.items()):
        print(f"{_shown(topic)}  {path}")
    return 0
