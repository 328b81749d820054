"""The 3-DOF helicopter's model, the simulated rig and its simulator node."""
