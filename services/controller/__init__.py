"""The controller (`velkin controller`).

Network-free: law.py (PID, feed-forward sum), limits.py (what makes a reference safe),
profiles.py (velkin's and the original's ways of controlling), core.py (one control period).
On Zenoh: client.py (the kinematics service), handlers.py (the queryables), loop.py (states in,
efforts out), service.py (the process). May import velkin.robot, velkin.transport,
velkin.schemas and velkin.process.
"""
