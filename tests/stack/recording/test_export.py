"""`velkin export`: a recording's channels as CSV files, checked against the recording they came
from (real states of the real simulator and controller, written by velkin's own MCAP sink), and
the memory it takes staying flat in the file's size."""

from __future__ import annotations

import csv
import json
import stat
import time
import tracemalloc
from pathlib import Path
from typing import Any

import msgspec
import pytest
from stacks import run_velkin

from velkin.recording.export import export_csv, file_name, seconds
from velkin.recording.mcap_io import load_run, recover
from velkin.recording.sink import McapSink
from velkin.scenarios.local_loop import control_loop
from velkin.schemas.base import encode


def record(path: Path, seconds_run: float) -> None:
    """A lockstep run of rrbot (a joint-velocity command), its states and references recorded."""
    with control_loop() as loop:
        loop.core.set_command("joint_velocity", (0.2, -0.1, 0.05), None)
        loop.run(seconds_run)
        messages: list[tuple[str, Any]] = [("sim/joint_states", s) for s in loop.states]
        messages += [("controller/reference", r) for r in loop.references]
    with path.open("wb") as stream:
        sink = McapSink(stream, "rrbot", flush_interval_s=0.05)
        sink.start()
        for key, message in messages:
            sink.queue.put(f"rrbot/{key}", encode(message), message.stamp_ns)
        sink.close()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("export") / "run.mcap"
    record(path, 0.5)
    return path


def test_each_channel_is_a_csv_with_a_row_per_message(recording: Path, tmp_path: Path) -> None:
    files = export_csv(recording, tmp_path)
    assert set(files) == {"/rrbot/sim/joint_states", "/rrbot/controller/reference"}
    run = load_run(recording)
    with files["/rrbot/sim/joint_states"].open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == len(run.states) == 500
    assert list(rows[0])[:4] == ["log_time_s", "seq", "stamp_s", "sim_time_s"]
    for row, state in zip(rows, run.states, strict=True):
        assert int(row["seq"]) == state.seq
        assert row["stamp_s"] == seconds(state.stamp_ns)
        assert [float(row[f"position.{i}"]) for i in range(3)] == state.position  # exact
        assert row["name.2"] == "joint3"
        assert row["held"] == "false"
    with files["/rrbot/controller/reference"].open() as stream:
        references = list(csv.DictReader(stream))
    assert len(references) == len(run.references)
    assert references[-1]["mode"] == "joint_velocity"
    assert json.loads(references[-1]["joint_velocity.0"]) == run.references[-1].joint_velocity[0]
    assert references[0]["end_effector_velocity"] == ""  # null outside tool modes


def test_channels_select_and_the_command_line_says_where(recording: Path, tmp_path: Path) -> None:
    result = run_velkin(
        "export", str(recording), "--csv", str(tmp_path), "--channels", "*/sim/joint_states"
    )
    assert result.returncode == 0, result.stderr
    assert [p.name for p in tmp_path.iterdir()] == [file_name("/rrbot/sim/joint_states")]
    assert "rrbot.sim.joint_states.csv" in result.stdout
    none = run_velkin("export", str(recording), "--csv", str(tmp_path), "--channels", "nothing/*")
    assert none.returncode == 1


def test_seconds_are_exact() -> None:
    assert seconds(1_797_606_955_668_554_648) == "1797606955.668554648"
    assert seconds(-1_500_000_000) == "-1.500000000"


def _repeated(path: Path, states: list[Any], copies: int) -> Path:
    """The states `copies` times over (renumbered), written as the recorder writes: its chunks
    flushed as the messages come, not all at the end."""
    with path.open("wb") as stream:
        sink = McapSink(stream, "rrbot", flush_interval_s=0.02)
        sink.start()
        for copy in range(copies):
            time.sleep(0.05)  # a flush between copies
            for state in states:
                again = msgspec.structs.replace(state, seq=copy * len(states) + state.seq)
                sink.queue.put("rrbot/sim/joint_states", encode(again), again.stamp_ns)
        sink.close()
    return path


def _peak_bytes(recording: Path, output: Path) -> int:
    tracemalloc.start()
    export_csv(recording, output)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_memory_stays_flat_in_the_files_size(recording: Path, tmp_path: Path) -> None:
    states = load_run(recording).states
    small = _repeated(tmp_path / "small.mcap", states, 2)
    large = _repeated(tmp_path / "large.mcap", states, 16)
    assert large.stat().st_size > 6 * small.stat().st_size
    peaks = [_peak_bytes(path, tmp_path / path.stem) for path in (small, large)]
    assert peaks[1] < 1.3 * peaks[0], f"peak {peaks[1]} B for 8x the messages, {peaks[0]} B for 1x"


def _hostile(path: Path, states: list[Any], extra: dict[str, bytes]) -> Path:
    """The states, a 300,000-deep array among them, and one message on each `extra` key, written
    by velkin's own sink."""
    with path.open("wb") as stream:
        sink = McapSink(stream, "rrbot", flush_interval_s=0.05)
        sink.start()
        for i, state in enumerate(states):
            sink.queue.put("rrbot/sim/joint_states", encode(state), state.stamp_ns)
            if i == len(states) // 2:
                deep = b"[" * 300_000 + b"]" * 300_000
                sink.queue.put("rrbot/sim/joint_states", deep, state.stamp_ns)
        for key, payload in extra.items():
            sink.queue.put(key, payload, states[-1].stamp_ns)
        sink.close()
    return path


def test_a_hostile_sample_is_left_out_and_counted_and_no_two_channels_share_a_file(
    recording: Path, tmp_path: Path
) -> None:
    states = load_run(recording).states
    keys = ["rrbot/a/b", "rrbot/a.b", "rrbot/" + "x" * 300, "rrbot/nul\0here", "rrbot/ünï/☃"]
    hostile = _hostile(tmp_path / "hostile.mcap", states, dict.fromkeys(keys, b'{"v": 1}'))
    result = run_velkin("export", str(hostile), "--csv", str(tmp_path / "csv"))
    assert result.returncode == 0, result.stderr
    left_out = [line for line in result.stderr.splitlines() if "left out" in line]
    assert len(left_out) == 1, "one line"
    assert left_out[0].endswith("/rrbot/sim/joint_states: 1"), left_out
    files = sorted((tmp_path / "csv").iterdir())
    assert len(files) == 1 + len(keys), "one file a channel"
    assert all(len(p.name.encode()) <= 255 for p in files)
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in files), "it holds the run"
    with (tmp_path / "csv" / "rrbot.sim.joint_states.csv").open() as stream:
        assert len(list(csv.DictReader(stream))) == len(states), "every other sample"
    for path in files:
        if path.name != "rrbot.sim.joint_states.csv":
            with path.open() as stream:
                assert [row["v"] for row in csv.DictReader(stream)] == ["1"], path.name


def test_an_unfinished_file_is_exported_as_far_as_it_goes(recording: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = _repeated(tmp_path / "run.mcap", load_run(recording).states, 4).read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    recovered = recover(cut, tmp_path / "fixed.mcap")
    result = run_velkin("export", str(cut), "--csv", str(tmp_path / "csv"))
    assert result.returncode == 0, result.stderr
    assert "unfinished" in result.stderr
    assert "velkin record --recover" in result.stderr
    rows = 0
    for path in (tmp_path / "csv").iterdir():
        with path.open() as stream:
            rows += len(list(csv.DictReader(stream)))
    assert rows == recovered > 0, "what --recover reads"
