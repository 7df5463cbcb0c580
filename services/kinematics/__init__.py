"""The kinematics service (`velkin kinematics`): the robot's kinematics as Zenoh queryables.

service.py (flags, start-up, the queryables), handlers.py (the five queries), inverse_position.py
and inverse_velocity.py (those two requests), velocity.py (inverse velocity of any chain),
conditioning.py (controlled rows and their conditioning), served.py (the chain, and the closed
form where it has rrbot's structure), vectors.py (request vectors checked against the chain),
latest.py (the latest joint state), config.py.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.
"""
