"""Images that take seconds to make and a fraction of one to read back, kept on disk between runs.

Each image lives in one ``.npz`` file named by a digest of its key (the parameters and the version of the
code that makes it), with the key inside to check. The file is a stored zip, so reading it checks each
member's CRC-32: a truncated or damaged file is noticed, logged and made again. Files are written to a
temporary name and renamed into place, so a reader never sees half of one and two writers do not mix.
Of each name the :data:`KEEP` files written last stay, so that an older version's file does not linger
for ever (and two checkouts of different versions do not take turns making theirs).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
import time
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from teleview.common.images import Image, as_image

log = logging.getLogger("teleview.sim.cache")

Key = Mapping[str, str | int | float]
#: Files kept per name: the one just written and the one before it.
KEEP = 2


class CacheError(ValueError):
    """A cache file that cannot be used: unreadable, damaged, or made for another key."""


def cache_dir() -> Path:
    """Where teleview keeps its caches: ``$XDG_CACHE_HOME/teleview``, else ``~/.cache/teleview``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "teleview"


def cache_path(name: str, key: Key, directory: Path | None = None) -> Path:
    """The file of ``name`` made with ``key``: a change to any field of the key is another file."""
    digest = hashlib.sha256(_key_text(key).encode()).hexdigest()[:16]
    return (directory or cache_dir()) / f"{name}-{digest}.npz"


def _key_text(key: Key) -> str:
    return json.dumps(dict(key), sort_keys=True)


def read_image(path: Path, key: Key) -> Image:
    """The image cached at ``path`` for ``key``; :class:`CacheError` (or FileNotFoundError) if none is."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            stored = bytes(archive["key"]).decode()
            if stored != _key_text(key):
                raise CacheError(f"made for another key {stored}")
            image = archive["image"]
    except FileNotFoundError:
        raise
    except (OSError, EOFError, KeyError, UnicodeDecodeError, zipfile.BadZipFile) as exc:
        raise CacheError(str(exc) or type(exc).__name__) from exc
    except ValueError as exc:  # not an npz file at all, or a broken array header
        raise CacheError(str(exc)) from exc
    if image.dtype != np.uint8 or image.ndim != 3:
        raise CacheError(f"holds a {image.dtype} array of shape {image.shape}, not an image")
    return as_image(image)


def write_image(path: Path, key: Key, image: Image) -> None:
    """Cache ``image`` for ``key`` at ``path``: a temporary file renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with tmp.open("wb") as fh:
            np.savez(fh, image=image, key=np.frombuffer(_key_text(key).encode(), np.uint8))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def cached_image(
    name: str, key: Key, build: Callable[[], Image], *, directory: Path | None = None, what: str = ""
) -> Image:
    """The image of ``name`` and ``key`` from the cache; made with ``build`` (and cached) if it is not
    there or cannot be used. ``what`` names it in the log."""
    what = what or name
    path = cache_path(name, key, directory)
    started = time.monotonic()
    try:
        image = read_image(path, key)
    except FileNotFoundError:
        log.info("%s: not cached yet (%s); making it, which happens once per version", what, path)
    except CacheError as exc:
        log.warning("%s: cache %s unusable (%s); making it again", what, path, exc)
    else:
        log.info("%s: read from the cache in %.2f s (%s)", what, time.monotonic() - started, path)
        return image
    image = build()
    made = time.monotonic()
    try:
        write_image(path, key, image)
    except OSError as exc:
        log.warning("%s: cannot cache it in %s (%s); the next start makes it again", what, path.parent, exc)
    else:
        log.info(
            "%s: made in %.1f s, cached in %.2f s (%s)", what, made - started, time.monotonic() - made, path
        )
        _prune(path, name)
    return image


def _prune(path: Path, name: str) -> None:
    """Remove the files of ``name`` beside ``path`` (just written) beyond the :data:`KEEP` written last."""
    others = [p for p in path.parent.glob(f"{name}-*.npz") if p != path]
    others.sort(key=_written_ns, reverse=True)
    for old in others[KEEP - 1 :]:
        try:
            old.unlink()
        except OSError as exc:  # another process removed it first, or the directory is read-only
            log.debug("cache: cannot remove %s: %s", old, exc)
        else:
            log.info("cache: removed %s, made for another version", old)


def _written_ns(path: Path) -> int:
    try:
        return path.stat().st_mtime_ns
    except OSError:  # gone meanwhile (another process pruned it): the oldest of all
        return 0
