"""MCAP files are untrusted: a seeded fuzz of hostile files (tests/support/hostile_mcap.py)
through every reader of recordings. In process, each reader either reads a file or refuses it with a
ValueError (one line at the command line, exit 2). As real subprocesses, a sample of the worst
(zip bombs, a 1 GiB message, lengths beyond the file) through every command that reads
recordings: each succeeds or exits with one line, within MEMORY_BOUND_BYTES over the same command
on a small valid recording and TIME_BOUND_S, and writes nothing outside its output folder, and
that 0600."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hostile_mcap import STATE, Case, cases, channel, chunk, mcap, message, schema, valid
from peak_rss import peak_kib, wrapped

from velkin.recording.compare import compare_recordings
from velkin.recording.export import export_csv
from velkin.recording.inputs import recorded_inputs, recording
from velkin.recording.mcap_io import (
    load_run,
    read_messages,
    recorded_topics,
    recover,
    run_metadata,
)
from velkin.recording.sink import McapSink
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.viewing.recorded import recorded_choice

SEED, RANDOM_CASES = 23, 40
MEMORY_BOUND_BYTES = 256 << 20  # over the same command's peak on a small valid recording
TIME_BOUND_S = 30.0  # one command on one file, start-up (rerun, matplotlib) included
#: Every in-process reader on one file, in CPU time (this process's: a loaded machine stretches
#: the wall time, 2.6 s idle to 18 s beside another test worker); the widest takes 2.7 s.
IN_PROCESS_BOUND_S = 10.0
ALL_CASES = cases(SEED, RANDOM_CASES)


def _readers(path: Path, out: Path) -> None:
    """Every reader of recordings, in process (the comparison also against a valid file whose
    joint state differs, so that a matched pair is walked field by field)."""
    out.mkdir()
    other = out / "other.mcap"
    moved = {**STATE, "position": [0.5, -1e308, 10**400], "name": None}
    other.write_bytes(valid(["/rrbot/sim/joint_states"], [json.dumps(moved).encode()]))
    for reader in (
        lambda: export_csv(path, out / "csv"),
        lambda: load_run(path),
        lambda: list(read_messages(path)),
        lambda: recorded_topics(path),
        lambda: run_metadata(path),
        lambda: recorded_inputs(recording(path), 0.001),
        lambda: recorded_choice(run_metadata(path), None).model(),
        lambda: compare_recordings(path, path),
        lambda: compare_recordings(path, other),
        lambda: recover(path, out / "fixed.mcap"),
    ):
        refusal = None
        try:
            reader()
        except (ValueError, FileNotFoundError) as error:  # the command line says it in a line
            refusal = str(error)
        assert refusal is None or (refusal and "\n" not in refusal), refusal


@pytest.mark.parametrize("case", ALL_CASES, ids=lambda c: c.name)
def test_every_reader_reads_or_refuses_a_hostile_file(case: Case, tmp_path: Path) -> None:
    path = tmp_path / "hostile.mcap"
    path.write_bytes(case.data)
    started = time.process_time()
    _readers(path, tmp_path / "out")
    assert time.process_time() - started < IN_PROCESS_BOUND_S


@dataclass(frozen=True)
class Outcome:
    """How a command ended: its status, its stderr, its peak memory and its duration."""

    returncode: int
    stderr: str
    peak_bytes: int
    seconds: float


def run_measured(words: list[str], cwd: Path) -> Outcome:
    """`velkin WORDS` in cwd, to its end (killed after TIME_BOUND_S); its peak RSS (peak_rss.py:
    measured from a small parent, not from pytest's)."""
    with (
        tempfile.TemporaryFile() as err,  # outside cwd: the test checks what is written there
        tempfile.TemporaryDirectory() as scratch,
    ):
        peak = Path(scratch) / "peak"
        process = subprocess.Popen(
            wrapped(velkin_command(*words), peak),
            cwd=cwd,
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,
        )
        timer = threading.Timer(TIME_BOUND_S, lambda: os.killpg(process.pid, signal.SIGKILL))
        started = time.monotonic()
        timer.start()
        try:
            process.wait()
        finally:
            timer.cancel()
        err.seek(0)
        text = err.read().decode(errors="replace")
        peak_bytes = peak_kib(peak) * 1024 if peak.exists() else 0
    return Outcome(process.returncode, text, peak_bytes, time.monotonic() - started)


def _commands(path: Path, out: Path) -> dict[str, list[str]]:
    """Every command that reads a recording, writing into `out`."""
    port = free_loopback_port()
    return {
        "export": ["export", str(path), "--csv", str(out / "csv")],
        "view": ["view", "--from", str(path), "--save", str(out / "view.rrd")],
        "plot": ["plot", str(path), "--output-dir", str(out / "plots")],
        "recover": ["record", "--recover", str(path), "--output", str(out / "fixed.mcap")],
        "replay": ["replay", str(path), "--speed", "0", "--listen", f"tcp/127.0.0.1:{port}"],
        "resim": ["resim", str(path), "--output-dir", str(out / "resim")],
    }


#: The subprocess sample: each command on the 1 GiB message, and on one other hostile file.
WORST = "zstd-1GiB-message"
OTHER = {
    "export": "valid-hostile-topics",
    "view": "zstd-bomb-1GiB-chunk",
    "plot": "zstd-states-within-the-caps",  # 14,000 states from a file of 736 bytes
    "recover": next(c.name for c in ALL_CASES if c.name.endswith("-cut")),
    "replay": "record-length-16760904318626955264",
    "resim": "not-mcap",
}


def _small_valid(path: Path) -> Path:
    with path.open("wb") as stream:
        sink = McapSink(stream, "rrbot", flush_interval_s=0.05)
        sink.start()
        state = b'{"seq": 1, "stamp_ns": 1797606955000000000, "sim_time_s": 0.0}'
        sink.queue.put("rrbot/sim/joint_states", state, 1797606955000000000)
        sink.close()
    return path


def _files(folder: Path) -> dict[Path, float]:
    """Every file and folder under `folder`, with the time each file was last written."""
    return {p: p.stat().st_mtime if p.is_file() else 0.0 for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def baselines(tmp_path_factory: pytest.TempPathFactory) -> dict[str, int]:
    """Each command's peak memory on a small valid recording."""
    folder = tmp_path_factory.mktemp("baseline")
    valid = _small_valid(folder / "valid.mcap")
    peaks = {}
    for name, words in _commands(valid, folder / "out").items():
        outcome = run_measured(words, folder)
        assert "Traceback" not in outcome.stderr, outcome.stderr
        peaks[name] = outcome.peak_bytes
    _assert_private(folder / "out")
    assert len(list((folder / "out").rglob("*.*"))) >= 3, "a CSV, a view and a recovered file"
    return peaks


def _assert_private(folder: Path) -> None:
    """Every recording, CSV and view velkin wrote there is its owner's only: they hold the run."""
    for path in folder.rglob("*"):
        if path.suffix in (".mcap", ".csv", ".rrd"):
            assert stat.S_IMODE(path.stat().st_mode) == 0o600, path


def _sample() -> list[tuple[str, str]]:
    return [(command, WORST) for command in OTHER] + list(OTHER.items())


@pytest.mark.parametrize(("command", "case_name"), _sample())
def test_every_command_reads_or_refuses_a_hostile_file_in_bounds(
    command: str, case_name: str, baselines: dict[str, int], tmp_path: Path
) -> None:
    case = next(c for c in ALL_CASES if c.name == case_name)
    recordings, work = tmp_path / "recordings", tmp_path / "work"
    recordings.mkdir()
    work.mkdir()
    path = recordings / "hostile.mcap"
    path.write_bytes(case.data)
    out = work / "out"
    before = _files(tmp_path)
    outcome = run_measured(_commands(path, out)[command], work)
    assert outcome.seconds < TIME_BOUND_S, f"{command} on {case_name} still ran"
    assert "Traceback" not in outcome.stderr, outcome.stderr[-3000:]
    lines = outcome.stderr.strip().splitlines()
    if outcome.returncode != 0:
        assert outcome.returncode in (1, 2), outcome.stderr[-3000:]
        assert lines, "says why"
    if outcome.returncode == 2:
        assert lines[-1].startswith(f"velkin {command.replace('recover', 'record')}: "), lines[-1]
    grown = outcome.peak_bytes - baselines[command]
    assert grown < MEMORY_BOUND_BYTES, f"{command} on {case_name}: {grown >> 20} MiB over"
    changed = {p for p, t in _files(tmp_path).items() if before.get(p) != t}
    assert all(p == out or out in p.parents for p in changed), sorted(changed)
    _assert_private(out)


def _broken_recording(path: Path, size_bytes: int) -> int:
    """A file as a killed recorder leaves it (no footer), of many small incompressible messages
    in chunks of 1 MiB: `size_bytes` of them on disk."""
    inner = schema() + channel(1, "/rrbot/sim/joint_states")
    count = (1 << 20) // len(message(1, bytes(60)))
    chunks = []
    for n in range(size_bytes >> 20):
        data = os.urandom(60 * count)
        records = b"".join(message(1, data[i * 60 : i * 60 + 60], seq=i) for i in range(count))
        chunks.append(chunk((inner if n == 0 else b"") + records))
    path.write_bytes(mcap(*chunks, finished=False))
    return count * len(chunks)


@pytest.mark.slow
def test_recovery_streams_what_it_reads(tmp_path: Path) -> None:
    """`record --recover` of a 26 MB broken file grows no more than of a 1 MB one (it kept every
    message in a list: 389 MB for 26 MB)."""
    peaks = []
    for size in (1 << 20, 26 << 20):
        broken = tmp_path / f"broken-{size}.mcap"
        messages = _broken_recording(broken, size)
        fixed = tmp_path / f"fixed-{size}.mcap"
        words = ["record", "--recover", str(broken), "--output", str(fixed)]
        outcome = run_measured(words, tmp_path)
        assert outcome.returncode == 0, outcome.stderr
        assert f"recovered {messages} messages" in outcome.stderr, outcome.stderr
        peaks.append(outcome.peak_bytes)
    assert peaks[1] - peaks[0] < 32 << 20, f"{(peaks[1] - peaks[0]) >> 20} MiB more for 26x"
