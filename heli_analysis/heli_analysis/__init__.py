"""The lab's figures and numbers from bags and params files, without rclpy: the analysis verbs."""
