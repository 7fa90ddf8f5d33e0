"""Seed 001's servo camera (Fig. 3.9): a 6 mm lens on 3.75 µm pixels."""

LENS_M = 6.0e-3
PIXEL_M = 3.75e-6
FOCAL_PX = LENS_M / PIXEL_M  # 1600 px
