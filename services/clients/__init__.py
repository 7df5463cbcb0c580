"""A user's clients of a running stack: a command each, talking to the services over Zenoh.

- `call.py`: `velkin call`, one request to a velkin queryable and its reply printed
- `teleop.py`: `velkin teleop`, the tool driven from the keyboard (a dead-man on each key)

May import velkin.transport, velkin.robot, velkin.schemas and velkin.process; only the CLI
imports it.
"""
