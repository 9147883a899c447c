"""The ROS side: the interface table, node parameters, the node graph and the rclpy nodes."""
