"""`heli doctor`: what this machine means for a lab run, each finding with its fix."""
