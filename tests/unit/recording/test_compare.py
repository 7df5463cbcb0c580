"""`velkin resim`'s comparison of two recordings (velkin.recording.compare), on small MCAP files
written here: a number that differs is found with its seq and field, a NaN differs from a
number and not from a NaN, an integer beyond a float's range is compared, a message one file
lacks is missing rather than different, and wall-clock stamps are left out."""

from __future__ import annotations

import json
import math
from pathlib import Path

from mcap.writer import Writer

from velkin.recording.compare import compare_recordings
from velkin.recording.mcap_io import RUN_METADATA, topic_for_key

NS = "ns"


def state(seq: int, position: list[float], stamp_ns: int = 0) -> bytes:
    """A joint state, by json (a NaN as JSON's NaN literal, which velkin never writes and msgspec
    refuses: the comparison reads it with json)."""
    return json.dumps(
        {"seq": seq, "stamp_ns": stamp_ns, "sim_time_s": seq * 1e-3, "position": position}
    ).encode()


def recording(path: Path, states: list[bytes], references: list[bytes]) -> Path:
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.add_metadata(RUN_METADATA, {"namespace": NS})
        for key, messages in (("sim/joint_states", states), ("controller/reference", references)):
            schema = writer.register_schema(key, "jsonschema", b"{}")
            channel = writer.register_channel(topic_for_key(f"{NS}/{key}"), "json", schema)
            for i, data in enumerate(messages):
                writer.add_message(channel, log_time=i, data=data, publish_time=i)
        writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
    return path


def test_a_difference_is_found_where_it_is_and_stamps_are_left_out(tmp_path: Path) -> None:
    reference = [json.dumps({"seq": s, "mode": "tool", "limiters": []}).encode() for s in range(3)]
    a = recording(
        tmp_path / "a.mcap",
        [state(0, [0.0, 1.0]), state(1, [0.5, 1.0]), state(2, [0.5, 1.0]), state(3, [1.0, 1.0])],
        reference,
    )
    changed = [json.dumps({"seq": 1, "mode": "joint", "limiters": []}).encode()]
    b = recording(
        tmp_path / "b.mcap",
        [state(0, [0.0, 1.0], stamp_ns=99), state(1, [0.5, 1.25]), state(2, [0.5, math.nan])],
        [reference[0], *changed, reference[2]],
    )
    states, references = compare_recordings(a, b)
    assert states.stream == "sim/joint_states"
    assert (states.messages_a, states.messages_b, states.matched, states.missing) == (4, 3, 3, 1)
    assert (states.largest, states.largest_at) == (0.25, "seq 1 position[1]")
    assert (states.differing, states.first_differing_seq) == (2, 1), "the NaN differs too"
    assert not states.identical
    assert (references.differing, references.largest) == (1, 0.0), "a mode, not a number"
    same = compare_recordings(a, a)
    assert len(same) == 2
    assert all(d.identical and d.largest == 0.0 for d in same)


def test_nan_at_the_same_field_is_no_difference_and_huge_integers_compare(tmp_path: Path) -> None:
    huge = 10**400  # beyond a float: its difference is infinite, its equality none
    a = recording(tmp_path / "a.mcap", [state(0, [math.nan, 1.0]), state(1, [huge, 1.0])], [])
    b = recording(
        tmp_path / "b.mcap",
        [state(0, [math.nan, 1.0], stamp_ns=5), state(1, [huge + 1, 1.0])],
        [],
    )
    (states,) = compare_recordings(a, b)
    assert (states.matched, states.differing, states.first_differing_seq) == (2, 1, 1)
    assert (states.largest, states.largest_at) == (math.inf, "seq 1 position[0]")
    (again,) = compare_recordings(
        a, recording(tmp_path / "c.mcap", [state(0, [math.nan, 1.0])], [])
    )
    assert again.differing == 0, "NaN against NaN: the same"
