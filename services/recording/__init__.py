"""Recordings: MCAP reading, writing and salvage (mcap_io.py), the recorder process and replay.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.
"""
