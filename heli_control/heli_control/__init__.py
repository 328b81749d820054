"""Gain design (PD, travel-rate P, elevation PID, LQR), the per-sample law, the controller."""
