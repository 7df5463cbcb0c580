"""A recording keeps every message of an interactive lockstep session whose recorder is starved
of CPU: the simulator never runs further ahead of its recorder than the recorder keeps
(sim.pacing.RecorderPace). Here the recorder runs a tenth of the time (stopped and let go on in
turn) beside a busy process, while a user changes the command every 0.5 s and a client floods
the stack with requests that do not decode. The same session with a simulator that does not wait
(--recorder-wait-s 0) lost 25,814 messages in 20 s on this machine, and none waiting
(`python benchmarks/recording_load.py --seconds 20 --recorder-share 0.1 --busy-rt 0 --clock
lockstep --max-rtf 0`; without those flags it measures 5-minute sessions on both clocks)."""

from __future__ import annotations

from pathlib import Path

import pytest
from loaded_session import Load, recorded_session

from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig

SECONDS = 6.0


@pytest.mark.slow
@pytest.mark.serial
def test_a_lockstep_session_with_a_starved_recorder_is_recorded_with_nothing_missing(
    tmp_path: Path,
) -> None:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",  # as fast as it may go: the recorder is the slowest part
        log_dir=tmp_path / "logs",
    )
    load = Load(seconds=SECONDS, busy_normal=1, busy_rt=0, recorder_share=0.1)
    kept = recorded_session(config, load, tmp_path / "session.mcap")
    print(f"\n{kept}")
    assert kept.run_metadata, "the file has its run's metadata"
    assert kept.missing == dict.fromkeys(kept.missing, 0), "no stream misses a message"
    assert (kept.recorder_gaps, kept.recorder_dropped) == (0, 0)
    assert kept.sim_waits > 0, "the simulator stood for its recorder"
    assert kept.sim_timeouts == 0, "and never gave it up: it was slow, not frozen"
    assert kept.bad_requests > 0.5 * load.flood_hz * SECONDS, "the flood ran"
    assert kept.recorded_s > 0.9 * kept.seconds, "the file covers the session"
    assert kept.states > 100 * kept.seconds, "the arm moved on all along"
