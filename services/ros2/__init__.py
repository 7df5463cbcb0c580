"""velkin's face to ROS 2 over rmw_zenoh (`velkin ros2`): no ROS 2 installed, only Zenoh."""
