"""``teleview bench tls``: what TLS with mutual authentication costs on a link, against plain TCP on the
same one. A router listens on both; rounds alternate between them (TCP, TLS, TCP, TLS, ...), each with a
fresh sim-gimbal + onboard as a client of the router and a probe as another client, so both see the
same machine at the same time. Figures: the attitude's age on arrival (its capture on the drone to the
probe, one clock) and the frames' (published to arrived, and captured to arrived), p50 and p95."""

from __future__ import annotations

import contextlib
import json
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from teleview.common import keys, messages
from teleview.common.certs import make_certs
from teleview.demo.bench_rig import pct
from teleview.harness.processes import LOOPBACK, Probe, Process, free_port

V = "uav1"


def _tls_file(path: Path, certs: Path, host: str, mode: str) -> str:
    role = "listen" if mode == "router" else "connect"
    tls = {
        "root_ca_certificate": str(certs / "ca.pem"),
        "enable_mtls": True,
        f"{role}_certificate": str(certs / f"{host}.pem"),
        f"{role}_private_key": str(certs / f"{host}.key"),
    }
    path.write_text(json.dumps({"mode": mode, "transport": {"link": {"tls": tls}}}))
    return str(path)


@contextlib.contextmanager
def _round(endpoint: str, configs: dict[str, str | None], seconds: float) -> Iterator[dict[str, list[float]]]:
    """sim-gimbal + onboard (a client at ``endpoint``) and a probe measuring for ``seconds``."""
    udp = free_port(socket.SOCK_DGRAM)
    gimbal = Process(["sim-gimbal", "--listen", f"udp:{LOOPBACK}:{udp}"])
    onboard = Process(
        [
            "onboard",
            "--connect", endpoint,
            "--zenoh-config", str(configs["drone"] or configs["plain"]),
            "--gimbal", f"udp:{LOOPBACK}:{udp}",
            "--ptz-fps", "15",
            "--omni-fps", "5",
        ]
    )  # fmt: skip
    probe: Probe | None = None
    try:
        gimbal.wait_for("sim-gimbal: listening", 30)
        onboard.wait_for(r"reached the peer at", 60)
        probe = Probe([endpoint], zenoh_config=configs["probe"] or configs["plain"], mode="client")
        ages: dict[str, list[float]] = {"attitude": [], "frame_net": [], "frame": []}
        attitude, ptz = keys.gimbal_attitude(V), keys.camera(V, "ptz", "h264")

        def on_attitude(sample: object) -> None:
            now = time.time_ns()
            reading = messages.decode(sample.payload.to_bytes(), messages.AttitudeSample)  # type: ignore[attr-defined]
            ages["attitude"].append((now - reading.capture_ns) / 1e6)

        def on_frame(sample: object) -> None:
            now = time.time_ns()
            attachment = sample.attachment  # type: ignore[attr-defined]
            if attachment is None:
                return
            header = messages.decode(attachment.to_bytes(), messages.FrameHeader)
            ages["frame_net"].append((now - header.publish_ns) / 1e6)
            ages["frame"].append((now - header.capture_ns) / 1e6)

        subs = [
            probe.session.declare_subscriber(attitude, on_attitude),
            probe.session.declare_subscriber(ptz, on_frame),
        ]
        first = time.monotonic()
        while not ages["frame"] and time.monotonic() - first < 60:
            time.sleep(0.05)  # the first frame (the world is made once); polling a list, not synchronising
        for values in ages.values():
            values.clear()
        time.sleep(seconds)  # the measurement window itself
        for sub in subs:
            sub.undeclare()
        yield {k: list(v) for k, v in ages.items()}
    finally:
        if probe is not None:
            probe.close()
        onboard.stop(30)
        gimbal.stop(15)


def run(seconds: float, rounds: int, json_path: str | None) -> int:
    with tempfile.TemporaryDirectory(prefix="teleview-bench-tls-") as tmp_name:
        tmp = Path(tmp_name)
        certs = tmp / "certs"
        make_certs(certs, ["ground", "drone1"], alt_names={"ground": [LOOPBACK]})
        tcp, tls = f"tcp/{LOOPBACK}:{free_port()}", f"tls/{LOOPBACK}:{free_port()}"
        router_file = _tls_file(tmp / "router.json5", certs, "ground", "router")
        plain = tmp / "plain.json5"
        plain.write_text(json.dumps({"mode": "client"}))
        router = Process(["router", "--config", router_file, "--listen", tcp, "--listen", tls])
        results: dict[str, dict[str, list[float]]] = {"tcp": {}, "tls": {}}
        try:
            router.wait_for(r"router \S+: up", 60)
            configs: dict[str, dict[str, str | None]] = {
                "tcp": {"drone": None, "probe": None, "plain": str(plain)},
                "tls": {
                    "drone": _tls_file(tmp / "drone.json5", certs, "drone1", "client"),
                    "probe": _tls_file(tmp / "probe.json5", certs, "ground", "client"),
                    "plain": str(plain),
                },
            }
            for n in range(rounds):
                for name, endpoint in (("tcp", tcp), ("tls", tls)):
                    print(f"bench tls: round {n + 1}/{rounds}, {name} ...", file=sys.stderr, flush=True)
                    with _round(endpoint, configs[name], seconds) as ages:
                        for key, values in ages.items():
                            results[name].setdefault(key, []).extend(values)
        finally:
            router.stop(15)
    figures = {
        name: {
            f"{key}_ms": {"p50": pct(values, 50), "p95": pct(values, 95), "n": len(values)}
            for key, values in measured.items()
        }
        for name, measured in results.items()
    }
    columns = ("attitude_ms", "frame_net_ms", "frame_ms")
    print("link  " + "".join(f"{c.removesuffix('_ms'):>12} p50 {'p95':>6}" for c in columns))
    for name, f in figures.items():
        print(f"{name:<5} " + "".join(f"{f[c]['p50']:>16} {f[c]['p95']:>6}" for c in columns))
    extra = figures["tls"]["attitude_ms"]["p50"] - figures["tcp"]["attitude_ms"]["p50"]
    print(
        f"TLS adds {extra:.1f} ms to the attitude's p50 ({figures['tls']['attitude_ms']['n']} and "
        f"{figures['tcp']['attitude_ms']['n']} samples, {rounds} interleaved rounds of {seconds:.0f} s each)"
    )
    if json_path:
        Path(json_path).write_text(json.dumps(figures, indent=2))
    return 0
