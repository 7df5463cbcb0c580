"""The kinematics service (`velkin kinematics`): the robot's kinematics as Zenoh queryables.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.
"""
