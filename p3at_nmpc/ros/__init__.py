"""The rclpy nodes: thin glue around the core objects (the only place that imports rclpy)."""
