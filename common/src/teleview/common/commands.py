"""The shared tooling's subcommands: ``netem`` (latency and faults injected into Zenoh links)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from teleview.common.cli import Groups, UsageError, block_until, wait_for_signal

if TYPE_CHECKING:
    from teleview.common.netem import Link, Profile

GROUP = "netem"
GROUP_HELP = "inject latency, jitter, bandwidth limits and outages into TCP links (Toxiproxy)"


def register(groups: Groups) -> None:
    p = groups.command(
        GROUP,
        "proxy",
        "proxy links through Toxiproxy with a profile, until stopped",
        run_proxy,
        group_help=GROUP_HELP,
    )
    p.add_argument(
        "--link",
        action="append",
        default=[],
        required=True,
        metavar="NAME=LISTEN,UPSTREAM",
        help="a link: connect to LISTEN (HOST:PORT) instead of UPSTREAM, e.g. "
        "onboard=127.0.0.1:17447,127.0.0.1:7447 (repeatable)",
    )
    _api_argument(p, "use a running Toxiproxy's API instead of starting one")
    _profile_arguments(p)
    s = groups.command(GROUP, "set", "change the profile of running links", run_set)
    _api_argument(s, "the Toxiproxy API", required=True)
    s.add_argument("--link", action="append", default=[], metavar="NAME", help="a link (default: all)")
    _profile_arguments(s)
    o = groups.command(GROUP, "outage", "take links down for SECONDS, then up again", run_outage)
    o.add_argument("seconds", type=float, help="how long the link is down")
    _api_argument(o, "the Toxiproxy API", required=True)
    o.add_argument("--link", action="append", default=[], metavar="NAME", help="a link (default: all)")
    groups.command(GROUP, "profiles", "list the built-in profiles", run_profiles)


def _api_argument(parser: argparse.ArgumentParser, help_text: str, *, required: bool = False) -> None:
    parser.add_argument("--api", required=required, metavar="URL", help=f"{help_text} (http://HOST:PORT)")


def _profile_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile",
        default="custom",
        help="wifi-good, wifi-bad, lte, satcom, clean, or custom (the values below only)",
    )
    parser.add_argument("--latency-ms", type=float, help="one-way latency on each direction")
    parser.add_argument("--jitter-ms", type=float, help="latency jitter")
    parser.add_argument("--rate-mbps", type=float, help="bandwidth on each direction, MB/s (0: unlimited)")


def _profile(args: argparse.Namespace) -> Profile:
    from teleview.common.netem import profile

    rate = None if args.rate_mbps is None else round(args.rate_mbps * 1e6)
    return profile(args.profile, latency_ms=args.latency_ms, jitter_ms=args.jitter_ms, rate_bytes_s=rate)


def run_proxy(args: argparse.Namespace) -> int:
    from teleview.common.netem import NetemError, Toxiproxy, ToxiproxyServer

    specs = []
    for text in args.link:
        name, sep, rest = text.partition("=")
        listen, comma, upstream = rest.partition(",")
        if not (sep and comma and name and ":" in listen and ":" in upstream):
            raise UsageError(f"--link {text!r}: expected NAME=LISTEN_HOST:PORT,UPSTREAM_HOST:PORT")
        specs.append((name, listen, upstream))
    stop = wait_for_signal()
    server = None
    try:
        chosen = _profile(args)
        if args.api:
            api = Toxiproxy(args.api)
        else:
            server = ToxiproxyServer().start()
            api = server.api
            print(f"teleview netem: Toxiproxy API at {api.url}", file=sys.stderr, flush=True)
        links = [api.link(*spec) for spec in specs]
        try:
            for link in links:
                link.apply(chosen)
                print(
                    f"teleview netem: {link.name} {link.listen} -> {link.upstream}: {chosen.describe()}",
                    file=sys.stderr,
                    flush=True,
                )
            block_until(stop)
        finally:
            for link in links:
                api.call("DELETE", f"/proxies/{link.name}")
    except NetemError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if server is not None:
            server.stop()
    return 0


def _chosen_links(args: argparse.Namespace) -> list[Link]:
    from teleview.common.netem import NetemError, Toxiproxy

    links = Toxiproxy(args.api).links()
    if args.link:
        unknown = set(args.link) - {link.name for link in links}
        if unknown:
            raise NetemError(
                f"no link named {', '.join(sorted(unknown))} (have: {[link.name for link in links]})"
            )
        links = [link for link in links if link.name in args.link]
    return links


def run_set(args: argparse.Namespace) -> int:
    from teleview.common.netem import NetemError

    try:
        chosen = _profile(args)
        for link in _chosen_links(args):
            link.apply(chosen)
            print(f"teleview netem: {link.name}: {chosen.describe()}", file=sys.stderr, flush=True)
    except NetemError as exc:
        raise UsageError(str(exc)) from None
    return 0


def run_outage(args: argparse.Namespace) -> int:
    from teleview.common.netem import NetemError

    if args.seconds < 0:
        raise UsageError(f"outage of {args.seconds} s: must not be negative")
    stop = wait_for_signal()
    try:
        links = _chosen_links(args)
        for link in links:
            link.set_enabled(False)
        names = ", ".join(link.name for link in links)
        print(f"teleview netem: {names} down", file=sys.stderr, flush=True)
        stop.wait(args.seconds)  # the outage itself (Ctrl-C ends it early)
        for link in links:
            link.set_enabled(True)
        print(f"teleview netem: {names} down for {args.seconds:g} s, up again", file=sys.stderr, flush=True)
    except NetemError as exc:
        raise UsageError(str(exc)) from None
    return 0


def run_profiles(_args: argparse.Namespace) -> int:
    from teleview.common.netem import PROFILES

    for p in PROFILES.values():
        print(p.describe())
    print("custom: --latency-ms, --jitter-ms, --rate-mbps; `netem outage SECONDS` for outages")
    return 0
