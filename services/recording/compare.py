"""How two recordings of a run differ, stream by stream: joint states, the commands to the
simulator and the controller's references, each message matched with the other recording's of
the same seq (the state it is of, or answers), wall-clock stamps left out.

Every number of a matched pair is compared (nested fields too: `position[1]`, `qd_ref[0]`), and
every other value (a mode, the limiters) must be equal. A value equal in both, a NaN or an
infinity at the same field included, is no difference. Two lockstep runs of the same inputs on
the same code differ by 0 (tests/stack/control/test_resim.py).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import msgspec

from velkin.recording.mcap_io import read_messages, recorded_namespace, topic_for_key
from velkin.recording.mcap_reader import MAX_DECODED_BYTES
from velkin.schemas import controller, sim

#: The streams a deterministic run repeats, by their key below the namespace.
COMPARED = (
    sim.JOINT_STATES.key,
    sim.DRIVE.key,
    sim.EFFORT.key,
    controller.REFERENCE.key,
)
WALL_CLOCK_FIELDS = frozenset({"stamp_ns"})


@dataclass(frozen=True)
class StreamDifference:
    """How one stream of run B differs from run A's."""

    stream: str
    messages_a: int
    messages_b: int
    matched: int  # messages of the same seq in both
    largest: float  # the largest absolute difference of any number of a matched pair
    largest_at: str  # where: "seq 6008 position[1]" ("" when none differs)
    differing: int  # matched pairs that differ in anything (a number or another value)
    first_differing_seq: int | None

    @property
    def identical(self) -> bool:
        """No difference in any message both recordings hold. A message one of them lacks is a
        sample its recorder lost (the streams are best effort; the recorder counts its gaps), not
        a difference of the runs: `missing` says how many."""
        return self.differing == 0 and self.matched > 0

    @property
    def missing(self) -> int:
        """Messages only one of the recordings holds."""
        return self.messages_a + self.messages_b - 2 * self.matched


def _streams(path: Path) -> dict[str, dict[int, dict[str, Any]]]:
    """The compared streams' messages by seq, decoded as JSON (msgspec: velkin wrote them),
    wall-clock stamps dropped, by key below the namespace, in one pass over the file."""
    namespace = recorded_namespace(path)
    key_of = {topic_for_key(f"{namespace}/{key}"): key for key in COMPARED}
    found: dict[str, dict[int, dict[str, Any]]] = {key: {} for key in COMPARED}
    for message in read_messages(path):
        key = key_of.get(message.topic)
        if key is not None and len(message.data) <= MAX_DECODED_BYTES:
            try:
                body = _decoded(message.data)
            except (ValueError, RecursionError):
                continue  # not a message of this stream: only one recording holds it
            if isinstance(body, dict) and isinstance(body.get("seq"), int):
                for field in WALL_CLOCK_FIELDS:
                    body.pop(field, None)
                found[key][body["seq"]] = body
    return found


def _decoded(data: bytes) -> Any:
    """A message's JSON: msgspec's decoder (about 4x json's), and json's for what msgspec
    refuses and json reads (NaN and Infinity, which velkin never writes)."""
    try:
        return msgspec.json.decode(data)
    except msgspec.DecodeError:
        return json.loads(data)


def _leaves(value: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """(path, value) of every leaf of a JSON value: `position[1]`, `twist.linear[0]`."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _leaves(item, f"{path}.{key}" if path else key)
    elif isinstance(value, list) and value and all(isinstance(v, int | float) for v in value):
        for i, item in enumerate(value):
            yield f"{path}[{i}]", item
    else:
        yield path, value


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _pair_difference(a: dict[str, Any], b: dict[str, Any]) -> tuple[float, str, bool]:
    """The largest numeric difference of two messages, where, and whether they differ at all."""
    if a == b:  # every leaf equal (json's one NaN object is equal to itself here too)
        return 0.0, "", False
    leaves_b = dict(_leaves(b))
    largest, where, differs = 0.0, "", set(dict(_leaves(a))) != set(leaves_b)
    for path, value in _leaves(a):
        other = leaves_b.get(path)
        if _number(value) and _number(other):
            gap = _gap(value, cast(float, other))
            if gap > largest or (math.isnan(gap) and not math.isnan(largest)):
                largest, where = gap, path
            differs = differs or gap != 0.0
        elif value != other:
            differs = True
    return largest, where, differs


def _gap(value: float, other: float) -> float:
    """|value - other|: 0 for equal values (a NaN or an infinity at both sides too), NaN for a
    NaN against a number, inf for an integer too large for a float that differs."""
    if value == other:
        return 0.0
    try:
        first, second = float(value), float(other)
    except OverflowError:  # an integer beyond a float's range
        return math.inf
    return 0.0 if math.isnan(first) and math.isnan(second) else abs(first - second)


def compare_stream(
    key: str, first: dict[int, dict[str, Any]], second: dict[int, dict[str, Any]]
) -> StreamDifference:
    """How stream `key` of recording b (`second`, its messages by seq) differs from a's."""
    largest, largest_at, differing, first_seq = 0.0, "", 0, None
    for seq in sorted(set(first) & set(second)):
        gap, where, differs = _pair_difference(first[seq], second[seq])
        if differs:
            differing += 1
            first_seq = seq if first_seq is None else first_seq
        if gap > largest:
            largest, largest_at = gap, f"seq {seq} {where}"
    matched = len(set(first) & set(second))
    return StreamDifference(
        key, len(first), len(second), matched, largest, largest_at, differing, first_seq
    )


def compare_recordings(a: Path, b: Path) -> list[StreamDifference]:
    """Each compared stream that either recording holds."""
    first, second = _streams(a), _streams(b)
    differences = [compare_stream(key, first[key], second[key]) for key in COMPARED]
    return [d for d in differences if d.messages_a or d.messages_b]


def table(differences: list[StreamDifference]) -> str:
    """The differences as a table, one stream a line."""
    rows = [
        (
            "stream",
            "messages A",
            "messages B",
            "matched",
            "largest difference",
            "differing",
            "missing",
        )
    ]
    for d in differences:
        where = f" ({d.largest_at})" if d.largest_at else ""
        rows.append(
            (
                d.stream,
                str(d.messages_a),
                str(d.messages_b),
                str(d.matched),
                f"{d.largest:.3g}{where}",
                str(d.differing)
                + ("" if d.first_differing_seq is None else f" from seq {d.first_differing_seq}"),
                str(d.missing),
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)
