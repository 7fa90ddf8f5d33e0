"""The ground station router's Zenoh file for a fleet (``teleview deploy router-config``): mutual TLS on its
listener and an access control that allows each host what its role needs on its own vehicle's or cell's
keys, and denies everything else.

Zenoh matches a rule's key expressions by inclusion, so the rules are an allowlist under
``default_permission: "deny"``: a put on a wider key (``teleview/**``) is included in none of them and is
refused, where a deny under "allow" would let it through. ``ingress`` is what a client sends the router,
``egress`` what the router sends a client. ``deploy/zenoh/ground-router.json5`` is this module's output
for the example fleet (a test holds them together).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from teleview.common.keys import check_id, prefix

#: The camera keys a vehicle publishes on, by codec.
_CAMERAS = ("cam/*/jpeg", "cam/*/h264", "cam/*/hevc")
#: What the ground makes for the pages: its composites, and what a page that composes itself needs.
_VIEWS = ("view/composite", "view/delayed")
_PAGE = ("page/pose", "page/picture", "page/cameras")
#: The video a page composing the view itself is sent as it comes (the operator relays, never decodes).
_VIDEO = ("cam/*/h264", "cam/*/hevc")
_COVERAGE = "calibrate/coverage"


@dataclass(frozen=True)
class Fleet:
    """Who is who: vehicle id -> its onboard host, the ground stations' hosts, the operators', viewers',
    and cell id -> its host (servo and stereo source). Hosts are certificate common names.
    ``cell_commanders``: the hosts that may command the cells' servos (start, stop, a goal): none unless
    named, not even a station. ``studies``: the hosts that may set the vehicles' display delay (a study's
    runs) besides the stations."""

    vehicles: Mapping[str, str]
    stations: Sequence[str]
    operators: Sequence[str] = ()
    viewers: Sequence[str] = ()
    cells: Mapping[str, str] = field(default_factory=dict)
    cell_commanders: Sequence[str] = ()
    studies: Sequence[str] = ()

    def check(self) -> Fleet:
        if not self.vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        if not self.stations:
            raise ValueError("a fleet needs a ground station (its router's host)")
        for ident in (*self.vehicles, *self.cells):
            check_id(ident)
        return self


def _rule(
    ident: str, messages: Sequence[str], flow: str | Sequence[str], keys: Sequence[str]
) -> dict[str, Any]:
    flows = [flow] if isinstance(flow, str) else list(flow)
    return {
        "id": ident,
        "messages": list(messages),
        "flows": flows,
        "permission": "allow",
        "key_exprs": list(keys),
    }


def _vehicle_rules(v: str) -> list[dict[str, Any]]:
    k = prefix(v)
    return [
        # The drone: cameras, attitude, clock and health out; commands, link reports, keyframe requests in.
        _rule(
            f"{v}-publishes",
            ["put", "liveliness_token"],
            "ingress",
            [
                *(f"{k}/{c}" for c in _CAMERAS),
                f"{k}/gimbal/attitude",
                f"{k}/body/attitude",
                f"{k}/body/pose",
                f"{k}/health/onboard",
            ],
        ),
        _rule(f"{v}-clock", ["declare_queryable", "reply"], "ingress", [f"{k}/clock"]),
        _rule(
            f"{v}-listens",
            ["declare_subscriber"],
            "ingress",
            [f"{k}/gimbal/cmd", f"{k}/link/feedback", f"{k}/cam/*/keyframe"],
        ),
        _rule(f"{v}-receives", ["put", "query", "declare_subscriber"], "egress", [f"{k}/**"]),
    ]


def _cell_rules(c: str) -> list[dict[str, Any]]:
    k = prefix(c)
    out = ("servo/state", "servo/pose", "servo/cmd", "stereo/jpeg", "health/servo", "health/stereo-source")
    return [
        _rule(f"{c}-publishes", ["put", "liveliness_token"], "ingress", [f"{k}/{key}" for key in out]),
        _rule(f"{c}-clock", ["declare_queryable", "reply"], "ingress", [f"{k}/clock"]),
        _rule(
            f"{c}-reads",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            [f"{k}/**"],
        ),
        _rule(
            f"{c}-receives", ["put", "query", "liveliness_token", "declare_subscriber"], "egress", [f"{k}/**"]
        ),
    ]


def _station_rules(vs: Sequence[str], cs: Sequence[str]) -> list[dict[str, Any]]:
    """The ground station: reads everything of the vehicles and cells; puts the views, its link reports,
    keyframe requests, the display delay, its health and a calibration capture's coverage (of a
    vehicle's cameras or a cell's stereo pair); not the cells' commands unless it is a cell commander."""
    puts = (
        "link/feedback",
        "cam/*/keyframe",
        "display/delay",
        "health/ground",
        "health/calibrate",
        _COVERAGE,
    )
    calibrating = ("health/calibrate", _COVERAGE)
    return [
        _rule(
            "station-publishes",
            ["put", "liveliness_token"],
            "ingress",
            [
                *(f"{k}/{key}" for k in vs for key in (*_VIEWS, *_PAGE, *puts)),
                *(f"{k}/{key}" for k in cs for key in calibrating),
            ],
        ),
        _rule(
            "station-reads",
            ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            [f"{k}/**" for k in (*vs, *cs)],
        ),
        _rule(
            "station-receives",
            ["put", "reply", "liveliness_token", "declare_subscriber", "declare_queryable"],
            "egress",
            [f"{k}/**" for k in (*vs, *cs)],
        ),
    ]


def _operator_rules(vs: Sequence[str]) -> list[dict[str, Any]]:
    """An operator page's server steers the gimbals, sets the display delay (a study's runs), watches the
    views (and a calibration's coverage), relays the video to the pages that compose and asks for their
    keyframes; it asks each vehicle's clock, whose time and boot its signed
    commands carry. A viewer only watches."""
    views = [f"{k}/{view}" for k in vs for view in (*_VIEWS, _COVERAGE)]
    # A page that composes is sent the vehicle's video through its server: an operator's, not a viewer's
    # (a viewer host sees the ground's views and no more).
    video = [f"{k}/{key}" for k in vs for key in (*_PAGE, *_VIDEO)]
    # A page that composes asks for a keyframe after a gap, through its server (rate-limited there).
    own = [f"{k}/{key}" for k in vs for key in ("gimbal/cmd", "health/operator", "cam/*/keyframe")]
    clocks = [f"{k}/clock" for k in vs]
    return [
        _rule("operator-publishes", ["put", "liveliness_token"], "ingress", own),
        _rule("operator-clock", ["query"], "ingress", clocks),
        _rule("operator-clock-replies", ["reply"], "egress", clocks),
        _rule("operator-reads", ["declare_subscriber"], "ingress", [*views, *video]),
        _rule("operator-receives", ["put", "declare_subscriber"], "egress", [*views, *video, *own]),
        # A viewer subscribes to the views and is sent them; it puts nothing (a forged view included).
        _rule("viewer-reads", ["declare_subscriber"], "ingress", views),
        _rule("viewer-receives", ["put"], "egress", views),
    ]


def _grant_rules(vs: Sequence[str], cs: Sequence[str]) -> list[dict[str, Any]]:
    """What only the hosts named for it may do: command the cells' servos, set the display delay."""
    rules = [
        _rule("commands-cells", ["put"], "ingress", [f"{k}/servo/cmd" for k in cs]),
        # The cells' clocks and boots, which its signed commands carry.
        _rule("asks-cells", ["query"], "ingress", [f"{k}/clock" for k in cs]),
        _rule("hears-cells", ["reply"], "egress", [f"{k}/clock" for k in cs]),
        _rule("sets-delay", ["put"], "ingress", [f"{k}/display/delay" for k in vs]),
    ]
    return [r for r in rules if r["key_exprs"]]  # Zenoh refuses a rule on no keys (a fleet with no cells)


def _subjects_and_policies(fleet: Fleet) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for v, host in fleet.vehicles.items():
        subjects.append({"id": v, "cert_common_names": [host]})
        policies.append(
            {"rules": [f"{v}-{p}" for p in ("publishes", "clock", "listens", "receives")], "subjects": [v]}
        )
    for role, hosts, names in (
        ("stations", fleet.stations, ["station-publishes", "station-reads", "station-receives"]),
        (
            "operators",
            fleet.operators,
            [
                "operator-publishes",
                "operator-clock",
                "operator-clock-replies",
                "operator-reads",
                "operator-receives",
            ],
        ),
        ("viewers", fleet.viewers, ["viewer-reads", "viewer-receives"]),
        (
            "cell-commanders",
            fleet.cell_commanders if fleet.cells else (),
            ["commands-cells", "asks-cells", "hears-cells"],
        ),
        ("studies", fleet.studies, ["sets-delay"]),
    ):
        if hosts:
            subjects.append({"id": role, "cert_common_names": list(hosts)})
            policies.append({"rules": names, "subjects": [role]})
    for c, host in fleet.cells.items():
        subjects.append({"id": c, "cert_common_names": [host]})
        policies.append(
            {"rules": [f"{c}-{p}" for p in ("publishes", "clock", "reads", "receives")], "subjects": [c]}
        )
    return subjects, policies


def access_control(fleet: Fleet) -> dict[str, Any]:
    """The ``access_control`` section for ``fleet``."""
    fleet.check()
    vs, cs = [prefix(v) for v in fleet.vehicles], [prefix(c) for c in fleet.cells]
    rules = [r for v in fleet.vehicles for r in _vehicle_rules(v)]
    rules += [*_station_rules(vs, cs), *_operator_rules(vs), *_grant_rules(vs, cs)]
    rules += [r for c in fleet.cells for r in _cell_rules(c)]
    subjects, policies = _subjects_and_policies(fleet)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_config(fleet: Fleet, *, listen: str, certs: str, host: str) -> str:
    """The router's JSON5 (JSON, with a header): ``listen`` endpoint, certificates under ``certs`` (the
    router's own named ``host``), mutual TLS, certificate expiry closing links, and the access control."""
    config = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": f"{certs}/ca.pem",
                    "listen_certificate": f"{certs}/{host}.pem",
                    "listen_private_key": f"{certs}/{host}.key",
                    "enable_mtls": True,
                    "close_link_on_expiration": True,
                }
            }
        },
        "access_control": access_control(fleet),
    }
    names = ", ".join(f"{v} ({h})" for v, h in fleet.vehicles.items())
    header = [
        "// The ground station's Zenoh router: `teleview router --config THIS`, or `zenohd -c THIS` (the",
        "// same file). Every other process is a client of it over TLS with mutual authentication: a host",
        "// whose certificate the deployment's CA (`teleview deploy certs`) did not sign gets no session.",
        "// The access control allows each host, by its certificate's common name, what its role needs and",
        "// denies the rest (an allowlist: a put on a wider key such as teleview/** is refused too).",
        f"// Vehicles: {names}. Made by `teleview deploy router-config`: make it again for another fleet.",
    ]
    return "\n".join(header) + "\n" + json.dumps(config, indent=2) + "\n"
