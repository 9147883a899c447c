"""rosbag2 files of the package's topics: storage, decoding, replay (no rclpy at import)."""
