"""``teleview deploy``: what a deployment on a drone and a ground station needs made once."""

from __future__ import annotations

import argparse
from pathlib import Path

from teleview.common.cli import Groups, UsageError


def register(groups: Groups) -> None:
    c = groups.command(
        "deploy",
        "certs",
        "a certificate authority and a key + certificate per host, for mutual TLS between the hosts",
        run_certs,
        group_help="what a deployment on a drone and a ground station needs made once",
    )
    c.add_argument("--out", required=True, metavar="DIR", help="where the files go (made if missing)")
    c.add_argument(
        "--hosts",
        required=True,
        metavar="NAME,NAME,...",
        help="the hosts, e.g. drone1,ground,operator1: each gets NAME.pem and NAME.key, NAME its common "
        "name (what the router's access control matches) and a subject alternative name",
    )
    c.add_argument(
        "--san",
        action="append",
        default=[],
        metavar="HOST=NAME[,NAME]",
        help="more DNS names or IP addresses HOST is reached by (repeatable)",
    )
    c.add_argument("--days", type=int, default=365, help="how long the certificates are valid")
    c.add_argument("--force", action="store_true", help="replace files that exist")


def _alt_names(specs: list[str]) -> dict[str, list[str]]:
    names: dict[str, list[str]] = {}
    for spec in specs:
        host, sep, rest = spec.partition("=")
        if not sep or not host or not rest:
            raise UsageError(f"--san {spec!r}: expected HOST=NAME[,NAME]")
        names.setdefault(host, []).extend(n for n in rest.split(",") if n)
    return names


def run_certs(args: argparse.Namespace) -> int:
    from teleview.common.certs import make_certs

    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
    written = make_certs(
        Path(args.out), hosts, alt_names=_alt_names(args.san), days=args.days, force=args.force
    )
    print(f"CA: {written.ca_cert} (key {written.ca_key}, 0600: keep it off the hosts)")
    for host, (cert, key) in written.hosts.items():
        print(f"{host}: {cert}, {key}")
    return 0
