"""Where a Rerun view goes (ViewerConfig: the arm and the sinks), and the RecordingStream that
sends it there: a spawned viewer, a running one, a gRPC server on 127.0.0.1, an .rrd file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr

from velkin.recording.mcap_io import open_private
from velkin.robot.selection import RobotChoice
from velkin.viewing.rerun_log import APPLICATION_ID


@dataclass(frozen=True)
class ViewerConfig:
    """Where the view goes, and of which arm."""

    robot: RobotChoice = field(default_factory=RobotChoice)
    spawn: bool = False
    connect: str | None = None
    serve_port: int | None = None
    save: Path | None = None
    batch_interval_s: float = 0.1
    queue_limit: int = 100_000  # frames kept waiting, per stream, before the oldest are dropped

    def describe(self) -> list[str]:
        return [
            *(["spawned viewer"] if self.spawn else []),
            *([f"viewer at {self.connect}"] if self.connect else []),
            *([f"gRPC server on 127.0.0.1:{self.serve_port}"] if self.serve_port else []),
            *([f"file {self.save}"] if self.save else []),
        ]


def open_recording(config: ViewerConfig, *, recording_id: str | None = None) -> rr.RecordingStream:
    """A RecordingStream with the configured sinks."""
    # Chunks of a quarter second: fewer, larger chunks cost the viewer less CPU, and a live view
    # that lags by that much is still live.
    batching = rr.ChunkBatcherConfig(flush_tick=0.25, flush_num_bytes=4 << 20)
    recording = rr.RecordingStream(
        APPLICATION_ID, recording_id=recording_id, batcher_config=batching
    )
    sinks: list[Any] = []
    if config.spawn:
        recording.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    if config.connect:
        sinks.append(rr.GrpcSink(config.connect))
    if config.serve_port:
        sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=config.serve_port))
    if config.save:
        config.save.parent.mkdir(parents=True, exist_ok=True)
        open_private(config.save).close()  # 0600 before Rerun writes into it: it holds the run
        sinks.append(rr.FileSink(str(config.save)))
    recording.set_sinks(*sinks)
    return recording
