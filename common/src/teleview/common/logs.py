"""One log format for every teleview process: one line per state change, on stderr."""

from __future__ import annotations

import logging


def setup_logging(*, verbose: bool = False) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    logging.getLogger("pymavlink").setLevel(logging.WARNING)
