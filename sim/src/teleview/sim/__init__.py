"""The simulated rig, usable by every component: the world, the cameras' renderers, the gimbal's dynamics."""
