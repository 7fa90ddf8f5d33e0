"""The servo cell's stereo camera: one interface (:mod:`base`), a driver per kind beside it."""
