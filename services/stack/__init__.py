"""Running stacks: starting, supervising, listing and stopping velkin's processes together.

- `launch.py`: each process a real subprocess, stopped by its own pid (the `Stack` of children)
- `router.py`: `velkin router`, a Zenoh router (a Python session in router mode)
- `up.py`: `velkin up`, router, simulator, kinematics and controller started together
- `supervise.py`: `velkin up`'s supervision, a child that exits is started again
- `ps.py`: `velkin ps`, what runs under a namespace
- `down.py`: `velkin down`, stop the stack `velkin up` runs under a namespace

What runs on a stack and how it is measured is velkin.scenarios; a user's clients (`velkin
call`, `velkin teleop`) are velkin.clients. May import every process role, velkin.viewing,
velkin.transport, velkin.robot, velkin.schemas and velkin.process; only velkin.scenarios and
the CLI import it.
"""
