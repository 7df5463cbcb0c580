"""velkin's face to ROS 2 over rmw_zenoh (`velkin ros2`): no ROS 2 installed, only Zenoh.

May import velkin.robot, velkin.transport, velkin.schemas and velkin.process.

- bridge.py: the process: velkin as a ROS 2 node.
- graph.py: how rmw_zenoh names things on Zenoh.
- messages.py: the ROS 2 messages velkin speaks, in CDR (rosbags' type store).
- relay.py: joint states and /tf out to ROS 2.
- commands.py: MoveIt Servo's commands in, as velkin commands.
"""
