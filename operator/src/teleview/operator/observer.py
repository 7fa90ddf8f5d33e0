"""What the operator page offers a mode that watches it (the usability study's, ``teleview operator
--study``): the interface it defines, and how it finds one. The page knows nothing of what such a mode
does; the mode knows the page only through this.

A mode is installed under the entry point group ``teleview.page_observers``: a function of the command's
arguments that gives a :class:`PageObserver`, or None when its flags were not given.
"""

from __future__ import annotations

import argparse
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from teleview.common.messages import CompositeHeader

GROUP = "teleview.page_observers"


class ObservedRun(Protocol):
    """What the page reads of a run an observer started on it: the display delay and view it asks for."""

    @property
    def delay_s(self) -> float: ...
    @property
    def prediction(self) -> bool: ...


class PageObserver(Protocol):
    """Hears each page's messages of its own (``study-*``) and sees each frame's metadata on its way to a
    page. ``session``: it sets each run's view and delay itself (the page may not choose the view)."""

    @property
    def session(self) -> bool: ...

    def hello(self) -> dict[str, Any]:
        """What a page is told when it connects."""
        ...

    def message(
        self, run: Any, msg: dict[str, Any], prediction: bool
    ) -> tuple[ObservedRun | None, dict[str, Any], tuple[float, float] | None]:
        """A page's message for the observer, with the page's run (None before one): the run after it,
        the answer for the page and an attitude (degrees) to send the gimbal to, if any; ValueError for a
        bad message."""
        ...

    def on_meta(self, meta: dict[str, Any], run: Any, header: CompositeHeader) -> None:
        """A frame's metadata for a page, with the page's run: the observer may add to it or take out."""
        ...


def find_observer(args: argparse.Namespace) -> PageObserver | None:
    """The installed observer that the command's arguments ask for, if any."""
    for entry in entry_points(group=GROUP):
        observer: PageObserver | None = entry.load()(args)
        if observer is not None:
            return observer
    return None
