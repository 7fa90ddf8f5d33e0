"""Who steers each vehicle: one pilot's page at a time per vehicle, and each vehicle's zoom as the pages
stepped it."""

from __future__ import annotations

from collections.abc import Sequence

#: One zoom key press: 25 % in or out, within the lens range.
ZOOM_STEP = 1.25


class Control:
    def __init__(self, vehicles: Sequence[str], zoom_range_mm: tuple[float, float]) -> None:
        #: Each vehicle's holder (a page's name), or None; the relay reads it for each frame's metadata.
        self.holders: dict[str, str | None] = dict.fromkeys(vehicles)
        self.zoom_min_mm, self.zoom_max_mm = zoom_range_mm
        self.zoom_mm = dict.fromkeys(vehicles, zoom_range_mm[0])

    def take(self, vehicle: str, page: str) -> bool | None:
        """``page`` steers ``vehicle``: True if it holds it now, None if it took it just now, False if
        another page holds it."""
        holder = self.holders[vehicle]
        if holder not in (None, page):
            return False
        if holder is None:
            self.holders[vehicle] = page
            return None
        return True

    def release(self, vehicle: str, page: str) -> bool:
        """``page`` gives ``vehicle`` up; whether it held it."""
        if self.holders[vehicle] != page:
            return False
        self.holders[vehicle] = None
        return True

    def zoom(self, vehicle: str, step: float) -> float:
        """One zoom step in (``step`` > 0) or out: the focal length to command, mm."""
        factor = ZOOM_STEP if step > 0 else 1 / ZOOM_STEP
        self.zoom_mm[vehicle] = min(self.zoom_max_mm, max(self.zoom_min_mm, self.zoom_mm[vehicle] * factor))
        return self.zoom_mm[vehicle]
