"""The operator component's subcommand: ``operator``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING

from teleview.common.cli import (
    Groups,
    UsageError,
    add_config_argument,
    add_network_arguments,
    config_default,
    network,
    wait_for_signal,
)

if TYPE_CHECKING:
    import ssl


def register(groups: Groups) -> None:
    _register_operator(groups)


def page_arguments(parser: argparse.ArgumentParser) -> None:
    """What serving the page takes: the rig, the network, where to serve it."""
    from teleview.common.sections import OperatorConfig

    add_config_argument(parser, "operator")
    add_network_arguments(parser)
    parser.add_argument(
        "--http",
        metavar="HOST:PORT",
        help=f"where to serve the page {config_default(OperatorConfig(), 'http')}",
    )
    parser.add_argument(
        "--tokens",
        type=_pairs("--tokens", ("pilot", "viewer")),
        metavar="pilot=FILE,viewer=FILE",
        help="files holding each role's token (operator.tokens; a role without one gets a new token at "
        "each start, shown only in the URL printed then). The pilot steers, the viewer watches",
    )
    parser.add_argument(
        "--tls",
        type=_pairs("--tls", ("cert", "key"), need_all=True),
        metavar="cert=FILE,key=FILE",
        help="serve HTTPS with this PEM certificate and key (operator.tls; the station's, from "
        "`teleview deploy certs`); the page then uses wss://",
    )
    parser.add_argument(
        "--hostnames",
        type=lambda text: [h.strip() for h in text.split(",") if h.strip()],
        metavar="NAME,NAME,...",
        help="names the page is reached by, besides IP addresses and localhost (operator.hostnames); a "
        "request for any other Host gets 403 (DNS rebinding)",
    )


def _pairs(flag: str, names: tuple[str, ...], *, need_all: bool = False) -> Callable[[str], dict[str, str]]:
    """``a=X,b=Y`` as a dict, each name one of ``names`` (all of them if ``need_all``)."""

    def parse(text: str) -> dict[str, str]:
        pairs = dict(item.partition("=")[::2] for item in text.split(",") if item.strip())
        bad = [k for k, v in pairs.items() if k not in names or not v]
        missing = [n for n in names if n not in pairs] if need_all else []
        if bad or missing or not pairs:
            raise argparse.ArgumentTypeError(
                f"{flag} takes {','.join(f'{n}=FILE' for n in names)}, got {text!r}"
            )
        return pairs

    return parse


def _register_operator(groups: Groups) -> None:

    o = groups.command(
        None, "operator", "the operator's web page: composite, HUD, keyboard and gamepad", run_operator
    )
    page_arguments(o)
    o.add_argument(
        "--vehicles",
        type=lambda text: [v.strip() for v in text.split(",") if v.strip()],
        metavar="ID,ID,...",
        help="more vehicles the page can pick (the rig's own, --id, is shown first); each page steers the "
        "one it shows",
    )
    study = o.add_argument_group("study mode (the usability study's runs on the page)")
    study.add_argument(
        "--study", metavar="RESULTS.jsonl", help="record the page's study runs here (kept whole)"
    )
    study.add_argument("--protocol", metavar="FILE", help="the study's protocol (default: seed 000's)")
    study.add_argument("--participant", default="participant", help="who is taking part (a name or a code)")
    o.set_defaults(session=False, order=None, results=None)


def host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--http (operator.http) must be HOST:PORT, got {text!r}")
    return host, int(port)


def run_operator(args: argparse.Namespace) -> int:
    import asyncio

    from teleview.common import lifeline
    from teleview.common.logs import setup_logging
    from teleview.common.rig import rig_for_command
    from teleview.common.session import EndpointError
    from teleview.operator.observer import find_observer
    from teleview.operator.page_access import TokenError, load_tokens
    from teleview.operator.server import OperatorServer, ServeError

    setup_logging(verbose=args.verbose)
    rig = rig_for_command(args, "operator")
    observer = find_observer(args)  # the study's mode, if its flags ask for it
    host, port = host_port(rig.operator.http)
    try:
        tokens = load_tokens({str(role): path for role, path in rig.operator.tokens.items()})
    except TokenError as exc:
        raise UsageError(str(exc)) from None
    tls = None if rig.operator.tls is None else _tls_context(rig.operator.tls.cert, rig.operator.tls.key)
    stop = wait_for_signal()

    async def main() -> None:
        server = OperatorServer(
            vehicle=rig.vehicle,
            vehicles=rig.operator.vehicles,
            **network(args),
            host=host,
            port=port,
            zoom_range_mm=(rig.ptz.focal_min_mm, rig.ptz.focal_max_mm),
            full_stick_deg_s=rig.operator.full_stick_deg_s,
            study=observer,
            tokens=tokens,
            tls=tls,
            hostnames=rig.operator.hostnames,
            page_compose=rig.operator.page_compose,
        )
        await server.start()
        lifeline.notify_ready()
        try:
            await asyncio.to_thread(stop.wait)  # the page is served meanwhile
        finally:
            await server.close()

    try:
        asyncio.run(main())
    except (ServeError, EndpointError) as exc:
        raise UsageError(str(exc)) from None
    return 0


def _tls_context(cert: str, key: str) -> ssl.SSLContext:
    """The page's HTTPS context; :class:`UsageError` naming a file it cannot use."""
    import ssl

    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        context.load_cert_chain(cert, key)
    except (OSError, ssl.SSLError) as exc:
        raise UsageError(f"operator.tls: cannot use {cert} with {key}: {exc}") from None
    return context
