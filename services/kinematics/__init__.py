"""The kinematics service (`velkin kinematics`): the robot's kinematics as Zenoh queryables.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.

- service.py: the process: flags, start-up, the queryables.
- config.py: what it serves, and how inverse velocity damps near singularities.
- handlers.py: the five queries.
- served.py: the chain served, and the closed form where it has rrbot's structure.
- inverse_position.py: inverse position requests.
- inverse_velocity.py: inverse velocity requests.
- inverse_velocity_one.py: inverse velocity for one configuration, without a batch's arrays.
- velocity.py: inverse velocity of any chain (exact, damped, or the QP within limits).
- conditioning.py: the controlled rows of a Jacobian and their conditioning.
- vectors.py: request vectors checked against the chain.
- latest.py: the latest joint state, for requests that leave out `q`.
"""
