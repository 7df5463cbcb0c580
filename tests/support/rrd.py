"""Reading Rerun recordings back: entities, their batches and columns."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mcap.writer import Writer
from rerun.chunk import RrdReader


def entity_batches(rrd: Path) -> dict[str, list[Any]]:
    """Every chunk of an .rrd, as record batches, by entity path."""
    found: dict[str, list[Any]] = {}
    for chunk in RrdReader(rrd).store().stream():
        found.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return found


def column(batches: list[Any], name: str) -> list[Any]:
    """One component's rows over an entity's chunks, in simulation-time order when it has one."""
    rows: list[tuple[int, Any]] = []
    for batch in batches:
        if name not in batch.schema.names:
            continue
        values = batch.column(name).to_pylist()
        times = (
            batch.column("sim_time").cast("int64").to_pylist()
            if "sim_time" in batch.schema.names
            else [0] * len(values)
        )
        rows += list(zip(times, values, strict=True))
    return [value for _, value in sorted(rows, key=lambda row: row[0])]


def empty_recording(path: Path) -> Path:
    with path.open("wb") as file:
        writer = Writer(file)
        writer.start()
        writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
    return path


def rrd_holds(rrd: Path, needle: bytes) -> bool:
    """Whether the bytes are anywhere in the .rrd: its file, or any column of any chunk."""
    if needle in rrd.read_bytes():
        return True
    for chunk in RrdReader(rrd).store().stream():
        for column in chunk.to_record_batch().columns:
            arrays = getattr(column, "chunks", [column])  # a ChunkedArray's, or the array
            for array in arrays:
                if any(b is not None and needle in b.to_pybytes() for b in array.buffers()):
                    return True
    return False
