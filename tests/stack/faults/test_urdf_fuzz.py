"""A seeded fuzz of hostile URDFs (values, sizes, mesh paths, structures) through everything that
reads a URDF: the shared loader, the simulator's physics and the controller's rigid-body model
(Pinocchio), in one process for every case, and a handful of real velkin processes (viewer,
simulator, kinematics service). Each one either loads the URDF or refuses it in one line (exit 2),
within the stated time and memory, and the test's sentinel file outside the URDF's folder is
never read: its unique bytes appear in no output."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest
from hostile_urdfs import (
    MAX_LINE_CHARS,
    SENTINEL_NAME,
    SENTINEL_STL,
    Case,
    all_cases,
    error_lines,
    fuzzed,
    write_arm_folder,
)
from paths import SUPPORT
from peak_rss import peak_kib, wrapped
from rrd import empty_recording, rrd_holds

from velkin.stack.launch import free_loopback_port, velkin_command

SEED = 23
FUZZED = 150
#: The bounds: seconds a case may take in the loader (on a loaded 2-core machine), how much the
#: process that loads every case may grow over its start-up, and a velkin process's peak.
CASE_S = 10.0
GROWTH_MIB = 256
PROCESS_PEAK_MIB = 400
PROCESS_S = 60.0


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[Case, Path]]]:
    """Every case written to a folder of its own; the sentinel outside all of them."""
    root = tmp_path_factory.mktemp("fuzz")
    sentinel = root / "outside" / "sentinel.stl"
    sentinel.parent.mkdir()
    sentinel.write_text(SENTINEL_STL)
    written = []
    for i, case in enumerate([*all_cases(), *fuzzed(SEED, FUZZED)]):
        folder = write_arm_folder(root / "cases" / f"{i:03}")
        if case.link is not None:
            (folder / case.link).symlink_to(sentinel)
        path = folder / "arm.urdf"
        path.write_text(case.text(sentinel), encoding="utf-8")
        written.append((case, path))
    return sentinel, written


@pytest.fixture(scope="module")
def loaded(cases: tuple[Path, list[tuple[Case, Path]]]) -> tuple[list[dict[str, object]], int, str]:
    """Every case through the loader and the physics in one child process: its JSON lines, how
    much it grew (KiB), and everything it wrote."""
    _, written = cases
    script = SUPPORT / "hostile_urdfs.py"
    result = subprocess.run(
        [sys.executable, str(script), *(str(p) for _, p in written)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    lines = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    return lines[:-1], int(lines[-1]["grown_kib"]), result.stdout + result.stderr


def test_every_case_loads_or_is_refused_in_one_line_in_bounded_time_and_memory(
    cases: tuple[Path, list[tuple[Case, Path]]], loaded: tuple[list[dict[str, object]], int, str]
) -> None:
    _, written = cases
    results, grown_kib, _ = loaded
    assert len(results) == len(written)
    crashes = [
        (c.label, r["line"])
        for (c, _), r in zip(written, results, strict=True)
        if r["outcome"] == "crash"
    ]
    assert not crashes
    for (case, _), result in zip(written, results, strict=True):
        if result["outcome"] == "refused":
            line = str(result["line"])
            assert "\n" not in line, (case.label, line[:500])
            assert len(line) <= MAX_LINE_CHARS, (case.label, line[:500])
        assert float(str(result["seconds"])) < CASE_S, case.label
    assert grown_kib < GROWTH_MIB * 1024
    outcomes = [r["outcome"] for r in results]
    assert outcomes.count("ok") >= 10, "the fuzz must also make URDFs that load"


def test_no_case_reaches_the_sentinel(
    cases: tuple[Path, list[tuple[Case, Path]]], loaded: tuple[list[dict[str, object]], int, str]
) -> None:
    sentinel, written = cases
    results, _, output = loaded
    assert SENTINEL_NAME not in output
    for (case, path), result in zip(written, results, strict=True):
        for mesh in result.get("meshes", []):  # type: ignore[attr-defined]
            assert Path(mesh).is_relative_to(path.parent), (case.label, mesh)
            assert Path(mesh) != sentinel


def run_measured(*words: str) -> tuple[int, str, int]:
    """`velkin WORDS...` on a loopback port of its own, to its end (killed at PROCESS_S): its exit
    status, stderr, and peak resident memory (MiB)."""
    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    command = velkin_command(*words, "--listen", endpoint, "--connect", endpoint)
    peak = tmp_peak()
    process = subprocess.Popen(
        wrapped(command, peak),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "CI": "true"},
    )
    timer = threading.Timer(PROCESS_S, os.killpg, (process.pid, signal.SIGKILL))
    timer.start()
    try:
        assert process.stderr is not None
        stderr = process.stderr.read()
        process.wait()
    finally:
        timer.cancel()
    assert process.returncode != -signal.SIGKILL, f"velkin {words[0]} still ran at {PROCESS_S} s"
    return process.returncode, stderr, peak_kib(peak) // 1024


def tmp_peak() -> Path:
    """A fresh file for peak_rss.py to write into."""
    handle, name = tempfile.mkstemp(prefix="peak-")
    os.close(handle)
    return Path(name)


def test_real_processes_load_or_refuse_a_handful_and_never_embed_the_sentinel(
    cases: tuple[Path, list[tuple[Case, Path]]],
    loaded: tuple[list[dict[str, object]], int, str],
    tmp_path: Path,
) -> None:
    """Two accepted and two refused cases (one a mesh path at the sentinel): the viewer
    converts each (an .rrd without the sentinel's bytes) or exits 2 with one line; the simulator
    and the kinematics service refuse the refused ones the same way."""
    _, written = cases
    results, _, _ = loaded
    accepted = [p for (_, p), r in zip(written, results, strict=True) if r["outcome"] == "ok"][:2]
    refused = [p for (c, p), r in zip(written, results, strict=True) if r["outcome"] == "refused"]
    at_sentinel = [p for (c, p) in written if c.label == "symlink out"]
    chosen = [*accepted, refused[len(refused) // 2], *at_sentinel]
    recording = empty_recording(tmp_path / "empty.mcap")
    for n, path in enumerate(chosen):
        rrd = tmp_path / f"{n}.rrd"
        code, stderr, peak = run_measured(
            "view", "--from", str(recording), "--save", str(rrd), "--robot", str(path)
        )
        readers = [("view", code, stderr, peak)]
        if path not in accepted:
            for reader in ("sim", "kinematics"):
                readers.append((reader, *run_measured(reader, "--robot", str(path))))
        for reader, code, stderr, peak in readers:
            assert SENTINEL_NAME not in stderr
            assert peak < PROCESS_PEAK_MIB, (reader, path, peak)
            if path in accepted:
                assert code == 0, (reader, path, stderr[-2000:])
            else:
                assert code == 2, (reader, path, stderr[-2000:])
                assert len(error_lines(stderr)) == 1, (reader, path, stderr[-2000:])
        assert not (rrd.exists() and rrd_holds(rrd, SENTINEL_NAME.encode()))
