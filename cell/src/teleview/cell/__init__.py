"""Position-based visual servoing of a UR5 through vision dead time (seed 001, design §5)."""
