"""``teleview deploy``: what a deployment on a drone and a ground station needs made once; ``teleview
router``: the ground station's Zenoh router, which every other process is a client of."""

from __future__ import annotations

import argparse
from pathlib import Path

from teleview.common.cli import Groups, UsageError

#: Where a router listens when neither ``--listen`` nor its file says.
DEFAULT_ROUTER_LISTEN = "tcp/127.0.0.1:7447"


def register(groups: Groups) -> None:
    _register_certs(groups)
    _register_router(groups)


def _register_router(groups: Groups) -> None:
    r = groups.command(
        None,
        "router",
        "a Zenoh router (the ground station's): onboard, ground, operator and servo connect to it as clients",
        run_router,
    )
    r.add_argument(
        "--config",
        metavar="FILE.json5",
        help="the router's Zenoh JSON5 (deploy/zenoh/ground-router.json5: TLS, access control); `zenohd -c "
        "FILE` runs the same file",
    )
    r.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="where it listens (repeatable; default: the file's, else tcp/127.0.0.1:7447)",
    )
    r.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run_router(args: argparse.Namespace) -> int:
    import logging

    import zenoh

    from teleview.common.cli import block_until, wait_for_signal
    from teleview.common.logs import setup_logging
    from teleview.common.session import base_config, open_session

    setup_logging(verbose=args.verbose)
    listen = args.listen
    default = zenoh.Config().get_json("listen/endpoints")
    # The file read here first, so that a bad one is named as --config.
    files = base_config(args.config, flag="--config").get_json("listen/endpoints") if args.config else default
    if not listen and files == default:
        listen = [DEFAULT_ROUTER_LISTEN]
    stop = wait_for_signal()
    session = open_session(listen=listen, zenoh_config=args.config, mode="router")
    log = logging.getLogger("teleview.router")
    log.info("router %s: up (listen %s)", session.info.zid(), ", ".join(listen) or "the file's")
    try:
        block_until(stop)
    finally:
        session.close()
        log.info("router: stopped")
    return 0


def _register_certs(groups: Groups) -> None:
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
    c.add_argument(
        "--add",
        action="store_true",
        help="sign the new hosts with the CA already in --out (another vehicle or operator joins)",
    )


def _alt_names(specs: list[str]) -> dict[str, list[str]]:
    names: dict[str, list[str]] = {}
    for spec in specs:
        host, sep, rest = spec.partition("=")
        if not sep or not host or not rest:
            raise UsageError(f"--san {spec!r}: expected HOST=NAME[,NAME]")
        names.setdefault(host, []).extend(n for n in rest.split(",") if n)
    return names


def run_certs(args: argparse.Namespace) -> int:
    from teleview.common.certs import add_hosts, make_certs

    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
    written = (add_hosts if args.add else make_certs)(
        Path(args.out), hosts, alt_names=_alt_names(args.san), days=args.days, force=args.force
    )
    if not args.add:
        print(f"CA: {written.ca_cert} (key {written.ca_key}, 0600: keep it off the hosts)")
    for host, (cert, key) in written.hosts.items():
        print(f"{host}: {cert}, {key}")
    return 0
