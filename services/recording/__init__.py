"""Recordings: reading untrusted MCAP files within bounds (mcap_reader.py), velkin's conventions,
writing, reading and recovery (mcap_io.py), the recorder process, replay and export.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.
"""
