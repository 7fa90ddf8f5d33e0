"""A service whose thread dies stops and says why, rather than running on without it."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator

import pytest

from teleview.common import cli


@pytest.fixture
def handlers(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """wait_for_signal installs process-wide handlers: put the test process's back afterwards."""
    monkeypatch.setattr(threading, "excepthook", threading.excepthook)
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


@pytest.mark.usefixtures("handlers")
def test_a_thread_that_fails_stops_the_service_with_its_name_and_error(
    caplog: pytest.LogCaptureFixture,
) -> None:
    stop = cli.wait_for_signal()

    def render() -> None:
        raise TypeError("Encoding objects of type numpy.float64 is unsupported")

    thread = threading.Thread(target=render, name="ground-render")
    with caplog.at_level(logging.ERROR, logger="teleview"):
        thread.start()
        thread.join(5)
        with pytest.raises(
            cli.ThreadFailed, match="thread ground-render failed: TypeError: Encoding objects"
        ):
            cli.block_until(stop)
    assert stop.is_set()
    record = next(r for r in caplog.records if "ground-render" in r.getMessage())
    assert record.exc_info is not None and record.exc_info[0] is TypeError  # the traceback is in the log


@pytest.mark.usefixtures("handlers")
def test_a_signal_stops_the_service_without_a_failure() -> None:
    stop = cli.wait_for_signal()
    signal.raise_signal(signal.SIGTERM)
    cli.block_until(stop)  # returns: nothing failed
    assert stop.is_set() and stop.failure is None


def test_the_command_exits_1_and_names_the_thread(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def failing(_args: object) -> int:
        raise cli.ThreadFailed("thread onboard-ptz failed: OSError: camera gone")

    parser = cli.build_parser()
    args = parser.parse_args(["ground"])
    monkeypatch.setattr(args, "run", failing)
    monkeypatch.setattr(cli.argparse.ArgumentParser, "parse_args", lambda *_a, **_k: args)
    assert cli.main([]) == 1
    assert "teleview: error: thread onboard-ptz failed: OSError: camera gone" in capsys.readouterr().err
