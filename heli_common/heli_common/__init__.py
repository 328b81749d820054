"""What every heli node shares: runtime, QoS, parameters, topics, timing, conversions."""
