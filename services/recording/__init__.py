"""Recordings: the recorder, replay, export and comparison of MCAP files.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.

- recorder.py: `velkin record`: every sample under the namespace into an MCAP file.
- sink.py: the recorder's MCAP writer, its one thread and its bounded queue.
- progress.py: what the recorder says while it records: how far it has got, what it lost.
- mcap_io.py: velkin's MCAP conventions, writing, reading back and recovery.
- mcap_reader.py: reading an MCAP file that may be hostile, within bounds.
- foxglove.py: what Foxglove needs to show a recording's arm from the file alone.
- foxglove_channels.py: the recorder's Foxglove channels, written beside each batch.
- foxglove_scene.py: `/scene`, the obstacles of a recording's scene as a Foxglove SceneUpdate.
- replay.py: `velkin replay`: a recording published back onto Zenoh in its timing.
- export.py: `velkin export`: one CSV file per channel.
- compare.py: how two recordings of a run differ, stream by stream.
- inputs.py: a run's inputs (commands, gains, resets, its scene) and where each took effect.
"""
