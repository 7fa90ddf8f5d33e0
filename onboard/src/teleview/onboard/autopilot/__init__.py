"""The autopilot: the vehicle's position, velocity and rangefinder (one interface, drivers beside it)."""
