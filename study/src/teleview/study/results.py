"""A study's results file: one JSON line per finished run (with its path), rewritten through a temporary
file and a rename after each run, so a crash or Ctrl-C loses no finished run and never leaves the file
half-written; read back to resume where it stopped."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


class ResultsError(ValueError):
    """A results file that cannot be read; the message names it and the line."""


def run_key(record: dict[str, Any]) -> tuple[str, str, float, bool, str]:
    """What names a run in a protocol: operator, task, delay, prediction, start."""
    return (
        record["operator"],
        record["task"],
        float(record["delay_s"]),
        bool(record["prediction"]),
        record.get("start", ""),
    )


def read_results(path: Path) -> list[dict[str, Any]]:
    """The runs in ``path`` (none if it does not exist)."""
    if not path.exists():
        return []
    records = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            run_key(record)
        except (ValueError, KeyError, TypeError) as exc:
            raise ResultsError(f"{path}:{n}: not a study run ({exc})") from None
        records.append(record)
    return records


def write_results(path: Path, records: list[dict[str, Any]]) -> None:
    """All ``records``, one per line, replacing ``path`` whole."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w") as f:
        f.writelines(json.dumps(r) + "\n" for r in records)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json(path: Path, data: object) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)
