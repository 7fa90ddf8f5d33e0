"""Camera drivers behind one interface; ``sim`` renders the simulated rig."""
