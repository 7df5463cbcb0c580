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
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import json
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

from velkin.process import setup_logging
from velkin.recording.mcap_io import stream_messages

log = logging.getLogger("velkin.export")
NANOSECONDS = "_ns"


def seconds(nanoseconds: int) -> str:
    """An integer count of ns as exact decimal seconds."""
    sign, value = ("-", -nanoseconds) if nanoseconds < 0 else ("", nanoseconds)
    return f"{sign}{value // 1_000_000_000}.{value % 1_000_000_000:09d}"


def flatten(value: Any, prefix: str = "") -> Iterator[tuple[str, str]]:
    """(column, text) of every leaf of a JSON value; ns times as seconds."""
    if isinstance(value, dict):
        for key, item in value.items():
            name = f"{prefix}.{key}" if prefix else str(key)
            if name.endswith(NANOSECONDS) and isinstance(item, int) and not isinstance(item, bool):
                yield name[: -len(NANOSECONDS)] + "_s", seconds(item)
            else:
                yield from flatten(item, name)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from flatten(item, f"{prefix}.{i}" if prefix else str(i))
    elif value is None:
        yield prefix or "value", ""
    else:
        yield prefix or "value", value if isinstance(value, str) else json.dumps(value)


def _selected(topic: str, patterns: Sequence[str]) -> bool:
    key = topic.lstrip("/")
    return not patterns or any(fnmatch.fnmatch(key, p.lstrip("/")) for p in patterns)


def file_name(topic: str) -> str:
    """The CSV file of a channel: its key with dots for slashes."""
    return topic.strip("/").replace("/", ".") + ".csv"


def _rows(path: Path, patterns: Sequence[str]) -> Iterator[tuple[str, int, dict[str, str]]]:
    """(topic, log time, flattened fields) of every selected message that is JSON."""
    for message in stream_messages(path):  # a chunk at a time
        if not _selected(message.topic, patterns):
            continue
        try:
            body = json.loads(message.data)
        except ValueError:
            body = {"value": message.data.decode(errors="replace")}
        yield message.topic, message.log_time_ns, dict(flatten(body))


def export_csv(recording: Path, output_dir: Path, channels: Sequence[str] = ()) -> dict[str, Path]:
    """Write one CSV per selected channel; the file of each topic."""
    columns: dict[str, dict[str, None]] = {}  # ordered sets, in the order fields first come
    for topic, _, fields in _rows(recording, channels):
        columns.setdefault(topic, {}).update(dict.fromkeys(fields))
    output_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {topic: output_dir / file_name(topic) for topic in columns}
    streams: dict[str, TextIO] = {}
    writers: dict[str, Any] = {}
    try:
        for topic, names in columns.items():
            streams[topic] = files[topic].open("w", newline="", encoding="utf-8")
            writers[topic] = csv.writer(streams[topic])
            writers[topic].writerow(["log_time_s", *names])
        for topic, log_time_ns, fields in _rows(recording, channels):
            writers[topic].writerow(
                [seconds(log_time_ns), *(fields.get(name, "") for name in columns[topic])]
            )
    finally:
        for stream in streams.values():
            stream.close()
    return files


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
        print(f"{topic}  {path}")
    return 0
