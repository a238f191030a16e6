"""ros2 command line verbs on rclpy (see README)."""
