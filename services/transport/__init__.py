"""Zenoh for every velkin process: the shared flags and the session (session.py), serving and
calling queryables (rpc.py), which other instances of a service really run (instances.py), and
the control loop's streams.

May import velkin.schemas and velkin.process; never a process or a tool.
"""
