"""A recording cut short (no footer, a chunk half written) reads up to the cut, through the mcap
library's stream reader."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.writer import Writer

from teleview.common.recording import Recorded, read_messages


def write(path: Path, n: int, *, flush_every: int, finish: bool) -> None:
    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("teleview/uav1/health/test", "json", schema)
        for i in range(n):
            writer.add_message(channel, log_time=i, publish_time=i, data=json.dumps({"i": i}).encode())
            if i % flush_every == flush_every - 1:
                writer.flush()
        if finish:
            writer.finish()


def test_a_whole_recording_reads_whole(tmp_path: Path) -> None:
    path = tmp_path / "whole.mcap"
    write(path, 100, flush_every=10, finish=True)
    read = Recorded(path)
    assert [json.loads(m.data)["i"] for _, _, m in read_messages(path, read)] == list(range(100))
    assert not read.cut and read.messages == 100


def test_a_cut_recording_reads_every_chunk_before_the_cut(tmp_path: Path) -> None:
    """Written without finishing (SIGKILL), then cut anywhere in its last chunk: every chunk flushed
    whole before the cut is read, in order, and the reader says the file was cut."""
    path, cut = tmp_path / "killed.mcap", tmp_path / "cut.mcap"
    write(path, 95, flush_every=10, finish=False)  # 9 chunks flushed, 5 messages never left the writer
    data = path.read_bytes()
    for end in (len(data), len(data) - 1, len(data) - 40):
        cut.write_bytes(data[:end])
        read = Recorded(cut)
        got = [json.loads(m.data)["i"] for _, _, m in read_messages(cut, read)]
        assert read.cut
        assert got == list(range(len(got))) and len(got) in (80, 90), (end, len(got))
