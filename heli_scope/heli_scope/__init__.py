"""`heli scope`: live plots of the rig and a tuning panel, on Qt 6 (pyqtgraph)."""
