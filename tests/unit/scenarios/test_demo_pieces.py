"""The demo's pieces that need no stack: its table of what it recorded, from the file's own
statistics (a channel declared with no message in it is a row of 0, not a crash: `velkin demo
--part 1` raised KeyError on the /tf channel its short run left empty), and the namespace it
runs under, the robot's name."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import Writer

from velkin.scenarios.demo import channel_counts


def test_a_channel_without_messages_counts_zero(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema(name="x", encoding="jsonschema", data=b"{}")
        written = writer.register_channel(
            topic="/written", message_encoding="json", schema_id=schema
        )
        writer.register_channel(topic="/tf", message_encoding="json", schema_id=schema)
        for seq in range(3):
            writer.add_message(written, log_time=seq, data=b"{}", publish_time=seq, sequence=seq)
        writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
    assert channel_counts(path) == {"/written": 3, "/tf": 0}
