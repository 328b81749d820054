"""The real rig's board (Quanser's HIL SDK), the emulated board and the bridge node."""
