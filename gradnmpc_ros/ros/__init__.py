"""rclpy glue shared by the nodes: the parameter table and the message conversions."""
