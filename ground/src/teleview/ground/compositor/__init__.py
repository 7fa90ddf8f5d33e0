"""The compositor: the view the operator sees, made from the last PTZ frame and the omni camera for the
gimbal attitude at display time (design §4).

- :mod:`.modes`: the display modes (``predictive``, ``paper``, ``warp-only``, ``delayed``), the frames in
  and the composite out (:class:`Compositor`);
- :mod:`.view`: what one composite is made for, and the prediction on its coarse grid;
- :mod:`.predictive`: the ``predictive`` mode, made of the three below;
- :mod:`.ptz_warp`: the PTZ frame re-projected to the display attitude;
- :mod:`.omni_fill`: the omni where the PTZ has not seen, and its cells (:mod:`.cells`);
- :mod:`.seam`: the blend where the two meet, and the omni's exposure matched to the PTZ's.
"""

from teleview.ground.compositor.modes import MODES, Composite, CompositeMeta, Compositor, Frame, FrameError
from teleview.ground.compositor.view import Motion

__all__ = ["MODES", "Composite", "CompositeMeta", "Compositor", "Frame", "FrameError", "Motion"]
