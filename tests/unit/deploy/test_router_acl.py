"""Every key a service puts, from ``keys.py``, against the router's generated access control: each is
allowed for exactly the roles that put it and refused for every other (Zenoh's own key-expression
inclusion decides what a rule covers). A key added to ``keys.py`` without an entry here fails."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest
import zenoh

from teleview.common import keys
from teleview.deploy.router_acl import Fleet, access_control

FLEET = Fleet(
    vehicles={"uav1": "drone1"},
    stations=["ground"],
    operators=["operator1"],
    viewers=["viewer1"],
    cells={"cell1": "cellhost"},
    cell_commanders=["commander1"],
    studies=["study1"],
)
ROLES = {"drone1", "ground", "operator1", "viewer1", "cellhost", "commander1", "study1"}
V, C = "uav1", "cell1"
#: Per key function: the keys it makes (one per use) and the hosts that put on each.
PUTS: dict[str, list[tuple[str, set[str]]]] = {
    "camera": [(keys.camera(V, cam, codec), {"drone1"}) for cam in ("ptz", "omni") for codec in keys.CODECS],
    "keyframe_request": [(keys.keyframe_request(V, cam), {"ground", "operator1"}) for cam in ("ptz", "omni")],
    "page": [(keys.page(V, name), {"ground"}) for name in keys.PAGE],
    "view": [(keys.view(V, name), {"ground"}) for name in ("composite", "delayed")],
    "display_delay": [(keys.display_delay(V), {"ground", "study1"})],
    "calibration": [(keys.calibration(V), {"ground"}), (keys.calibration(C), {"ground"})],
    "gimbal_attitude": [(keys.gimbal_attitude(V), {"drone1"})],
    "body_attitude": [(keys.body_attitude(V), {"drone1"})],
    "body_pose": [(keys.body_pose(V), {"drone1"})],
    "gimbal_cmd": [(keys.gimbal_cmd(V), {"operator1"})],
    "link_feedback": [(keys.link_feedback(V), {"ground"})],
    "clock": [],  # a queryable, not a put: see the test of queries
    "health": [
        (keys.health(V, "onboard"), {"drone1"}),
        (keys.health(V, "ground"), {"ground"}),
        (keys.health(V, "calibrate"), {"ground"}),
        (keys.health(V, "operator"), {"operator1"}),
        (keys.health(C, "servo"), {"cellhost"}),
        (keys.health(C, "stereo-source"), {"cellhost"}),
        (keys.health(C, "calibrate"), {"ground"}),
    ],
    "stereo": [(keys.stereo(C), {"cellhost"})],
    "servo_pose": [(keys.servo_pose(C), {"cellhost"})],
    "servo_state": [(keys.servo_state(C), {"cellhost"})],
    # The cell's own sim-vision and stereo source stop it on a fault; beyond it, only a named commander.
    "servo_cmd": [(keys.servo_cmd(C), {"cellhost", "commander1"})],
}
NOT_PUT = {"check_id", "prefix", "everything"}  # names and patterns, not keys a service puts on


def allowed(acl: dict, host: str, message: str, flow: str, key: str) -> bool:
    """Whether the router lets ``host`` send ``message`` on ``key`` in ``flow``: a policy of one of its
    subjects names a rule for that message and flow whose key expressions include ``key``."""
    subjects = {s["id"] for s in acl["subjects"] if host in s["cert_common_names"]}
    rules = {r["id"]: r for r in acl["rules"]}
    target = zenoh.KeyExpr(key)
    for policy in acl["policies"]:
        if not subjects & set(policy["subjects"]):
            continue
        for rule in (rules[name] for name in policy["rules"]):
            covers = any(zenoh.KeyExpr(expr).includes(target) for expr in rule["key_exprs"])
            if message in rule["messages"] and flow in rule["flows"] and covers:
                return True
    return False


def key_functions() -> dict[str, Callable[..., str]]:
    return {
        name: fn
        for name, fn in inspect.getmembers(keys, inspect.isfunction)
        if not name.startswith("_") and fn.__module__ == keys.__name__
    }


def test_every_key_function_has_its_putters_named() -> None:
    missing = set(key_functions()) - set(PUTS) - NOT_PUT
    assert not missing, (
        f"keys.py makes {sorted(missing)}: say here who puts on them, and the ACL must allow it"
    )


@pytest.mark.parametrize(("key", "putters"), [case for cases in PUTS.values() for case in cases], ids=str)
def test_each_key_is_put_by_exactly_the_roles_that_need_it(key: str, putters: set[str]) -> None:
    acl = access_control(FLEET)
    got = {host for host in ROLES if allowed(acl, host, "put", "ingress", key)}
    assert got == putters, f"{key}: the router lets {sorted(got)} put, the services need {sorted(putters)}"


def test_viewers_put_nothing_and_only_the_operators_ask_the_clock() -> None:
    acl = access_control(FLEET)
    everything = [k for cases in PUTS.values() for k, _ in cases]
    assert not any(allowed(acl, "viewer1", "put", "ingress", k) for k in everything)
    assert allowed(acl, "viewer1", "declare_subscriber", "ingress", keys.view(V))
    askers = {h for h in ROLES if allowed(acl, h, "query", "ingress", keys.clock(V))}
    assert askers == {"ground", "operator1"}
    assert {h for h in ROLES if allowed(acl, h, "reply", "ingress", keys.clock(V))} == {"drone1"}


def test_without_a_named_commander_nobody_but_the_cell_commands_it() -> None:
    acl = access_control(Fleet(vehicles={V: "drone1"}, stations=["ground"], cells={C: "cellhost"}))
    assert {h for h in ROLES if allowed(acl, h, "put", "ingress", keys.servo_cmd(C))} == {"cellhost"}
