"""The recorder: every message of a lockstep run kept in MCAP, read back with the plain mcap reader;
a SIGKILLed recorder's file recovered; the same run converted to Rerun, replayed and plotted."""

from __future__ import annotations

import io
import json
import signal
import stat
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader
from stacks import start_observed_stack, wait_recorder

from velkin.recording.mcap_io import (
    RUN_METADATA,
    URDF_ATTACHMENT,
    MessageStream,
    load_run,
    recover,
)
from velkin.recording.replay import ReplayConfig, replay
from velkin.recording.sink import McapSink
from velkin.robot.model import urdf_path
from velkin.schemas import checked_in_schema_text, controller, sim
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.viewing.plot import plot_run
from velkin.viewing.rerun_sinks import ViewerConfig
from velkin.viewing.viewer import convert


def test_the_sink_writes_schemas_stamps_and_sequences() -> None:
    stream = io.BytesIO()
    sink = McapSink(stream, "ns", flush_interval_s=0.05)
    sink.start()
    state = (
        b'{"seq": 7, "stamp_ns": 123, "sim_time_s": 0.007, "position": [0,0,0], '
        b'"velocity": [0,0,0], "effort": [0,0,0]}'
    )
    sink._write_sample("ns/sim/joint_states", state, 456)
    sink._write_sample("ns/elsewhere", b"not json", 789)
    sink.submit_metadata("velkin.run", {"namespace": "ns"})
    sink.close()
    sink.close()  # twice is safe
    reader = make_reader(io.BytesIO(stream.getvalue()))
    messages = [
        (c.topic, s.name if s else None, m.log_time, m.publish_time, m.sequence)
        for s, c, m in reader.iter_messages()
    ]
    assert messages == [
        ("/ns/sim/joint_states", "JointState", 456, 123, 7),
        ("/ns/elsewhere", None, 789, 789, 0),
    ]
    assert [m.name for m in reader.iter_metadata()] == [
        "velkin.run",
        "velkin.recorder.gaps",
        "velkin.recorder.dropped",
    ]


def test_every_channel_has_its_checked_in_schema(recorded: dict[str, Any]) -> None:
    with recorded["path"].open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    topics = {c.topic: summary.schemas.get(c.schema_id) for c in summary.channels.values()}
    for topic, kind in (
        ("/rrbot/sim/joint_states", sim.JointState),
        ("/rrbot/sim/drive", sim.DriveCommand),
        ("/rrbot/controller/reference", controller.ControllerReference),
        ("/rrbot/trace/controller/end_effector_velocity", None),
    ):
        schema = topics[topic]
        assert schema is not None
        assert schema.encoding == "jsonschema"
        if kind is not None:
            assert schema.name == kind.__name__
            assert schema.data.decode() == checked_in_schema_text(kind)
    assert all(c.message_encoding == "json" for c in summary.channels.values())


def test_nothing_is_lost_no_seq_gap_and_counts_equal_what_was_published(
    recorded: dict[str, Any],
) -> None:
    assert recorded["codes"] == {"controller": 0, "kinematics": 0, "sim": 0, "recorder": 0}
    run = load_run(recorded["path"])
    seqs = [s.seq for s in run.states]
    assert seqs == list(range(recorded["last_seq"] + 1)), "every joint state from 0 to the last"
    assert len(run.states) > 2000
    references = [r.seq for r in run.references]
    assert references == sorted(references)
    assert len(set(references)) == len(references)
    assert len(run.references) >= len(run.states) - 2  # one per period the controller ran
    with recorded["path"].open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    assert summary.statistics is not None
    counts = {
        summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()
    }
    assert counts["/rrbot/sim/joint_states"] == recorded["last_seq"] + 1
    asked = "/rrbot/trace/recorder/status"  # the traces of the questions themselves apart
    said = {t: n for t, n in recorded["status"].channels.items() if t != asked}
    assert {t: n for t, n in counts.items() if t != asked} == said, (
        "what the recorder said it wrote"
    )
    answered = [
        r for r in run.references if r.mode == "end_effector_velocity" and r.halted_because is None
    ]
    assert len(answered) > 0
    assert counts["/rrbot/trace/controller/end_effector_velocity"] == 1, (
        "the one tool command given has its trace in the recording"
    )
    assert "/rrbot/trace/kinematics/inverse_velocity" not in counts, (
        "the controller inverts the kinematics itself: it asks the service nothing"
    )


def test_stamps_are_the_senders_and_the_run_configuration_is_in_the_metadata(
    recorded: dict[str, Any],
) -> None:
    with recorded["path"].open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        first = next(reader.iter_messages(topics=["/rrbot/sim/joint_states"]))
    run = metadata[RUN_METADATA]
    assert run["namespace"] == "rrbot"
    assert run["clock"] == "lockstep"
    assert run["profile"] == "velkin"
    assert float(run["control_rate_hz"]) == 1000.0
    assert json.loads(run["gains"])["kp"] == [50.0, 20.0, 10.0]
    assert run["velkin_version"]
    assert attachments[URDF_ATTACHMENT].decode() == urdf_path().read_text()
    _, _, message = first
    assert message.publish_time == json.loads(message.data)["stamp_ns"] <= message.log_time
    assert message.sequence == 0


def test_the_recording_is_its_owners_only(recorded: dict[str, Any]) -> None:
    """It holds the URDF and every command: mode 0600, not the umask's 0644."""
    assert stat.S_IMODE(recorded["path"].stat().st_mode) == 0o600


@pytest.mark.slow
def test_a_sigkilled_recorder_leaves_a_file_that_recovers_up_to_its_last_flush(
    tmp_path: Path,
) -> None:
    path = tmp_path / "killed.mcap"
    stack, up = start_observed_stack(tmp_path, record=path)
    with stack, open_session(up.options) as session:
        call(
            session,
            up.namespace,
            controller.JOINT_VELOCITY,
            controller.JointVelocityCommand(vq1=0.1, vq2=0.0, vq3=0.0),
        )
        counted = wait_recorder(session, up.namespace, lambda s: s.messages > 2000)
        written = counted.messages
        # two flushes later, everything counted above is on disk
        wait_recorder(session, up.namespace, lambda s: s.flushes >= counted.flushes + 2)
        recorder = next(c for c in stack.children if c.name == "recorder")
        recorder.process.send_signal(signal.SIGKILL)
        assert recorder.process.wait(timeout=10) == -signal.SIGKILL
    # the broken file has no footer, summary or index: the plain reader reads the last bytes as
    # a footer and gives up on it (mostly RecordLengthLimitExceeded, EndOfFile where the file
    # breaks off in a different place: both McapErrors)
    with pytest.raises(McapError), path.open("rb") as stream:
        list(make_reader(stream).iter_messages())
    fixed = tmp_path / "fixed.mcap"
    recovered = recover(path, fixed)
    assert recovered >= written > 1000
    with fixed.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None, "complete"
        assert summary.chunk_indexes, "and indexed"
        assert sum(1 for _ in reader.iter_messages()) == recovered
    complete = MessageStream(fixed, finished=True)
    assert sum(1 for _ in complete) == recovered
    assert complete.broke_off is None


def test_the_recording_converts_to_a_rerun_view_with_the_expected_entities(
    recorded: dict[str, Any], tmp_path: Path
) -> None:
    from rerun.chunk import RrdReader

    rrd = tmp_path / "run.rrd"
    run = convert(recorded["path"], ViewerConfig(save=rrd))
    summary = RrdReader(rrd).store().summary()
    entities = {line.split()[0] for line in summary.splitlines() if line.startswith("/")}
    expected = {
        "/transforms/joint1",
        "/transforms/joint2",
        "/transforms/joint3",
        "/plots/joint_velocity/actual",
        "/plots/joint_velocity/reference",
        "/plots/tool_velocity/actual",
        "/plots/tool_velocity/reference",
        "/plots/effort",
        "/plots/manipulability",
        "/plots/limiters",
        "/world/tool_path",
        "/world/commanded_velocity",
        "/services",
        "/tf_static",
        "/rrbot/visual_geometries/link3/visual_0",
    }
    assert expected <= entities, expected - entities
    rows: dict[str, int] = {}  # the summary has a line per chunk; static ones hold names, not data
    for line in summary.splitlines():
        if "rows=" in line and "static=False" in line:
            entity = line.split()[0]
            rows[entity] = rows.get(entity, 0) + int(line.split("rows=")[1].split()[0])
    assert rows["/plots/joint_velocity/actual"] == len(run.states)
    assert rows["/services"] == len(run.calls)


def test_replay_publishes_the_run_again_in_order(
    recorded: dict[str, Any], session_pair: tuple[zenoh.Session, zenoh.Session]
) -> None:
    server, client = session_pair
    seqs: list[int] = []
    done = threading.Event()
    last = recorded["last_seq"]

    def on_state(sample: zenoh.Sample) -> None:
        seqs.append(json.loads(sample.payload.to_bytes())["seq"])
        if seqs[-1] == last:
            done.set()

    client.declare_subscriber("again/sim/joint_states", on_state)  # the replay waits for it
    config = ReplayConfig(
        path=recorded["path"], speed=0.0, namespace="again", topics=("again/sim/**",)
    )
    sent = replay(config, server, threading.Event())
    assert done.wait(10)
    assert seqs == list(range(last + 1))
    counts = load_run(recorded["path"]).counts
    assert sent == counts["/rrbot/sim/joint_states"] + counts["/rrbot/sim/drive"]  # sim/** only


def test_replay_refuses_to_drive_a_live_arm(
    recorded: dict[str, Any], session_pair: tuple[zenoh.Session, zenoh.Session]
) -> None:
    server, client = session_pair
    token = client.liveliness().declare_token("busy/alive/sim")
    deadline = time.monotonic() + 10
    while not any(r.ok for r in server.liveliness().get("busy/alive/sim", timeout=1.0)):
        assert time.monotonic() < deadline, "the token reaches the other session"
    with pytest.raises(RuntimeError, match="sim running under busy/"):
        replay(ReplayConfig(path=recorded["path"], namespace="busy"), server, threading.Event())
    del token


def test_plots_are_written_with_units(recorded: dict[str, Any], tmp_path: Path) -> None:
    import matplotlib.image

    paths = plot_run(load_run(recorded["path"]), tmp_path / "plots")
    assert [p.name for p in paths] == [
        "joint_velocities.png",
        "tool_velocity.png",
        "tracking_error.png",
        "efforts.png",
        "manipulability.png",
        "limiters.png",
    ]
    for path in paths:
        image = matplotlib.image.imread(path)
        assert image.shape[0] >= 286  # a panel at least
        assert image.shape[1] > 800
