"""heli_offline: the nodes' logic without the middleware (heli sim, heli sweep)."""
