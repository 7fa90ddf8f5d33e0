"""``teleview deploy``: what a deployment on a drone and a ground station needs made once; ``teleview
router``: the ground station's Zenoh router, which every other process is a client of."""

from __future__ import annotations

import argparse
from pathlib import Path

from teleview.common.cli import Groups, UsageError

#: Where a router listens when neither ``--listen`` nor its file says.
DEFAULT_ROUTER_LISTEN = "tcp/127.0.0.1:7447"
#: How often the router tells systemd it lives (its units' WatchdogSec is ten of these).
HEARTBEAT_S = 1.0


def register(groups: Groups) -> None:
    _register_certs(groups)
    _register_router_config(groups)
    _register_router(groups)


def _pairs(flag: str, specs: list[str]) -> dict[str, str]:
    pairs: dict[str, str] = {}
    for spec in specs:
        ident, sep, host = spec.partition("=")
        if not sep or not ident or not host:
            raise UsageError(f"{flag} {spec!r}: expected ID=HOST, e.g. uav1=drone1")
        if ident in pairs:
            raise UsageError(f"{flag}: {ident} named twice")
        pairs[ident] = host
    return pairs


def _register_router_config(groups: Groups) -> None:
    r = groups.command(
        "deploy",
        "router-config",
        "the ground station router's Zenoh file for a fleet: mutual TLS and an access control that allows "
        "each host what its role needs on its own keys",
        run_router_config,
    )
    r.add_argument(
        "--vehicle",
        action="append",
        default=[],
        required=True,
        metavar="ID=HOST",
        help="a vehicle and its onboard host's certificate name, e.g. uav1=drone1 (repeatable)",
    )
    r.add_argument("--station", action="append", default=[], metavar="HOST", help="a ground station host")
    r.add_argument("--operator", action="append", default=[], metavar="HOST", help="an operator page's host")
    r.add_argument("--viewer", action="append", default=[], metavar="HOST", help="a host that may watch")
    r.add_argument("--cell", action="append", default=[], metavar="ID=HOST", help="a servo cell and its host")
    r.add_argument(
        "--cell-commander",
        action="append",
        default=[],
        metavar="HOST",
        help="a host that may command the cells' servos (none unless named, not even a station)",
    )
    r.add_argument(
        "--study",
        action="append",
        default=[],
        metavar="HOST",
        help="a host that may set the display delay besides the stations (a study's operator page)",
    )
    r.add_argument(
        "--listen", default="tls/0.0.0.0:7447", metavar="ENDPOINT", help="where the router listens"
    )
    r.add_argument("--certs", default="/etc/teleview/certs", metavar="DIR", help="where the certificates are")
    r.add_argument("--out", metavar="FILE", help="write here (default: standard output)")


def run_router_config(args: argparse.Namespace) -> int:
    import os
    import sys

    from teleview.common.session import check_endpoint
    from teleview.deploy.router_acl import Fleet, router_config

    stations = args.station or ["ground"]
    try:
        fleet = Fleet(
            vehicles=_pairs("--vehicle", args.vehicle),
            stations=stations,
            operators=args.operator,
            viewers=args.viewer,
            cells=_pairs("--cell", args.cell),
            cell_commanders=args.cell_commander,
            studies=args.study,
        ).check()
        check_endpoint(args.listen, role="listen")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    text = router_config(fleet, listen=args.listen, certs=args.certs, host=stations[0])
    if args.out is None:
        print(text, end="")
        return 0
    out = Path(args.out)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, out)
    except OSError as exc:
        raise UsageError(f"--out {out}: {exc.strerror or exc}") from None
    print(f"{out}: the router of {len(fleet.vehicles)} vehicle(s)", file=sys.stderr)
    return 0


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

    from teleview.common import sd_notify
    from teleview.common.cli import wait_for_signal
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
    sd_notify.notify("READY=1")
    try:
        while not stop.wait(HEARTBEAT_S):  # the beat systemd's watchdog listens for
            sd_notify.notify("WATCHDOG=1")
    finally:
        sd_notify.notify("STOPPING=1")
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
    c.add_argument(
        "--days", type=int, default=365, help="how long the hosts' certificates are valid (never past the CA)"
    )
    c.add_argument("--ca-days", type=int, default=3650, help="how long a new CA is valid (default: 10 years)")
    c.add_argument(
        "--ca-dir",
        metavar="DIR",
        help="where the CA's key is kept, apart from the hosts' files (default: ca/ under --out, 0700)",
    )
    c.add_argument(
        "--ca-passphrase-file",
        metavar="FILE",
        help="encrypt the CA's key with the passphrase in FILE (and read it so with --add)",
    )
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
    from teleview.common.certs import Authority, add_hosts, make_certs

    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
    passphrase = None
    if args.ca_passphrase_file:
        try:
            passphrase = Path(args.ca_passphrase_file).read_bytes().strip()
        except OSError as exc:
            raise UsageError(
                f"--ca-passphrase-file {args.ca_passphrase_file}: {exc.strerror or exc}"
            ) from None
        if not passphrase:
            raise UsageError(f"--ca-passphrase-file {args.ca_passphrase_file} is empty")
    authority = Authority(Path(args.ca_dir) if args.ca_dir else None, passphrase, args.ca_days)
    written = (add_hosts if args.add else make_certs)(
        Path(args.out),
        hosts,
        alt_names=_alt_names(args.san),
        days=args.days,
        authority=authority,
        force=args.force,
    )
    if not args.add:
        print(f"CA: {written.ca_cert} (key {written.ca_key}, 0600: keep it off the hosts)")
    for host, (cert, key) in written.hosts.items():
        print(f"{host}: {cert}, {key}")
    return 0
