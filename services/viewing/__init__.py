"""Looking at runs: the Rerun logger and viewer process, and the PNG plots.

May import velkin.recording (to read runs), velkin.robot, velkin.transport, velkin.schemas and
velkin.process.
"""
