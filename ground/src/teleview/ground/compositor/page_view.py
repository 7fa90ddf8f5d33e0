"""A view as the page's compositor takes it (``static/compose.js``): the matrices and camera models of a
:class:`~.view.CompositeView` in JSON, row by row, for the page to do the per-pixel work the ground's
``predictive`` mode does."""

from __future__ import annotations

import math

import numpy as np

from teleview.common.cameras import DualFisheye, KannalaBrandt
from teleview.ground.compositor.view import F64, CompositeView, OmniModel
from teleview.ground.predict import InspectionPlane

Json = dict[str, object]


def rows(m: F64) -> list[float]:
    """A matrix or vector, row by row."""
    return [float(v) for v in np.asarray(m, np.float64).ravel()]


def lens_json(lens: KannalaBrandt) -> Json:
    return {
        "fx": lens.fx,
        "fy": lens.fy,
        "cx": lens.cx,
        "cy": lens.cy,
        "k": list(lens.k),
        "width": lens.width,
        "height": lens.height,
        "maxThetaDeg": lens.max_theta_deg,
    }


def omni_model_json(model: OmniModel) -> Json:
    """One fisheye, or two back to back with the back lens's frame in the omni's."""
    if isinstance(model, DualFisheye):
        return {"front": lens_json(model.front), "back": lens_json(model.back), "rBack": rows(model.r_back)}
    return {"front": lens_json(model), "back": None, "rBack": None}


def plane_json(plane: InspectionPlane) -> Json | None:
    """The inspection plane, or None at infinity (a pure rotation)."""
    if math.isinf(plane.distance_m):
        return None
    return {"normal": [float(v) for v in plane.normal], "distanceM": plane.distance_m}


def page_view(
    view: CompositeView,
    model: OmniModel | None,
    *,
    plane: InspectionPlane,
    gain_bgr: tuple[float, float, float] | F64,
    feather_px: float,
    mode: str = "predictive",
) -> Json:
    """``view`` for ``compose.js``'s ``PageCompositor.draw`` (its ``View``); no omni part without a model.
    A view moved through the plane (the vehicle moved: ``view.plane``) takes that plane, and ``moved``."""
    omni: Json | None = None
    moved_through = view.plane if view.plane is not None and bool(np.any(view.centre_capture)) else None
    if model is not None:
        omni = {
            "model": omni_model_json(model),
            "rWo": rows(view.r_wo),
            "centreO": rows(view.centre_o),
            "plane": plane_json(plane if view.plane is None else view.plane),
            "gainBgr": [float(g) for g in gain_bgr],
        }
    return {
        "mode": mode,
        "kOut": rows(view.k_out),
        "kCap": rows(view.k_cap),
        "rDisplay": rows(view.r_display),
        "rCapture": rows(view.r_capture),
        "featherPx": feather_px,
        "omni": omni,
        "moved": None
        if moved_through is None
        else {
            "capture": rows(view.centre_capture),
            "normal": [float(v) for v in moved_through.normal],
            "distanceM": moved_through.distance_m,
        },
    }
