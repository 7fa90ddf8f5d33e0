"""Calibration of a rig's cameras (``teleview calibrate``): boards, views, and the fits for each camera."""
