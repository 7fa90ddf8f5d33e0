"""The onboard (Jetson) side: camera and gimbal drivers, and the simulated rig."""
