"""Bag files for heli on rosbags alone (no rclpy): a kill-safe writer, types, reading."""
