"""Grading: the lab's specs and `heli check`."""
