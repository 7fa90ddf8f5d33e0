"""Gimbal drivers behind one interface; ``sim`` holds the simulated dynamics."""
