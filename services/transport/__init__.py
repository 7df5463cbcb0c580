"""Zenoh for every velkin process.

May import velkin.schemas and velkin.process; never a process or a tool.

- session.py: the shared Zenoh flags, and the one session they open.
- rpc.py: serving and calling queryables: validation, error replies, traces, readiness.
- request_errors.py: what is wrong with a request, in words that name the field.
- instances.py: which other instances of a service really run.
- same_robot.py: every process runs on the simulator's URDF or not at all.
- streams.py: the control loop's streams (states, efforts, references) and who may send them.
- namespaces.py: the namespace where none is given: the robot's, or the one stack found.
"""
