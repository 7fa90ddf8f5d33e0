"""Signed commands: a receiver that expects named senders takes a command only from one of them, of the
deployment's CA, with a signature over this command on this key, newer than the last."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from teleview.common import messages
from teleview.common.certs import make_certs
from teleview.common.clock import RemoteClock
from teleview.common.command_auth import CommandRefused, CommandSigner, CommandVerifier, verifier_for
from teleview.common.config import ConfigError

KEY = "teleview/uav1/gimbal/cmd"


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> dict[str, CommandSigner | CommandVerifier]:
    tmp = tmp_path_factory.mktemp("pki")
    ours = make_certs(tmp / "ours", ["operator1", "viewer1"])
    theirs = make_certs(tmp / "theirs", ["operator1"])
    return {
        "verifier": CommandVerifier(ours.ca_cert, frozenset({"operator1"})),
        "operator1": CommandSigner(*ours.hosts["operator1"]),
        "viewer1": CommandSigner(*ours.hosts["viewer1"]),
        "impostor": CommandSigner(*theirs.hosts["operator1"]),
    }


def payload(yaw: float = 10.0) -> bytes:
    return messages.encode(messages.GimbalCommand(sent_ns=1, yaw=yaw))


def refusal(verifier: CommandVerifier, key: str, data: bytes, attachment: bytes | None) -> str:
    with pytest.raises(CommandRefused) as caught:
        verifier.check(key, data, attachment)
    return caught.value.reason


def test_an_expected_sender_of_the_ca_is_taken_and_named(pki: dict) -> None:
    data = payload()
    assert pki["verifier"].check(KEY, data, pki["operator1"].attachment(KEY, data)) == "operator1"


def test_every_other_command_is_refused_by_its_reason(pki: dict) -> None:
    v, data = pki["verifier"], payload()
    assert refusal(v, KEY, data, None) == "unsigned"
    assert refusal(v, KEY, data, b"not a signature") == "unsigned"
    assert refusal(v, KEY, data, pki["impostor"].attachment(KEY, data)) == "unknown_sender"
    assert refusal(v, KEY, data, pki["viewer1"].attachment(KEY, data)) == "unexpected_sender"
    signed = pki["operator1"].attachment(KEY, data)
    assert refusal(v, KEY, payload(40.0), signed) == "bad_signature"  # another command under its signature
    assert refusal(v, "teleview/uav2/gimbal/cmd", data, signed) == "bad_signature"  # another vehicle's key
    assert v.check(KEY, data, signed) == "operator1"
    assert refusal(v, KEY, data, signed) == "replayed"  # the same command again


def test_senders_without_a_ca_to_check_them_by_are_named(tmp_path: Path) -> None:
    assert verifier_for((), None, None, field="onboard") is None
    with pytest.raises(ConfigError, match=r"onboard.command_senders is set but there is no CA"):
        verifier_for(("operator1",), None, None, field="onboard")
    with pytest.raises(ConfigError, match=r"command_ca .*missing.pem"):
        verifier_for(("operator1",), str(tmp_path / "missing.pem"), None, field="onboard")


def receiver(boot: str, offset_s: float = 0.0) -> RemoteClock:
    """A receiver's clock as a sender knows it: its boot, and its clock ``offset_s`` from ours."""
    clock = RemoteClock("teleview/uav1/clock")
    t0 = time.time_ns()
    remote = t0 + round(offset_s * 1e9)
    clock.estimator.add(t0, remote, remote, t0)
    clock.boot_id = boot
    return clock


def test_a_receiver_with_a_boot_takes_commands_for_it_stamped_now(pki: dict, tmp_path: Path) -> None:
    """Signed for another boot (a recording from before a restart), for none, or stamped 2 s off the
    receiver's clock (the receiver here is this host: a mapping 2 s off is a command 2 s old, or ahead):
    refused, each by its reason."""
    ours = make_certs(tmp_path / "pki", ["operator1"])
    verifier = CommandVerifier(ours.ca_cert, frozenset({"operator1"}), boot_id="b2", window_s=1.0)
    signer, data = CommandSigner(*ours.hosts["operator1"]), payload()
    assert verifier.check(KEY, data, signer.attachment(KEY, data, receiver=receiver("b2"))) == "operator1"
    assert refusal(verifier, KEY, data, signer.attachment(KEY, data, receiver=receiver("b1"))) == "other_boot"
    assert refusal(verifier, KEY, data, signer.attachment(KEY, data)) == "other_boot"  # no boot named
    late = CommandSigner(*ours.hosts["operator1"])  # a fresh sender: its stamps start anew
    assert refusal(verifier, KEY, data, late.attachment(KEY, data, receiver=receiver("b2", -2.0))) == "stale"
    ahead = CommandSigner(*ours.hosts["operator1"])
    assert refusal(verifier, KEY, data, ahead.attachment(KEY, data, receiver=receiver("b2", 2.0))) == "future"


def test_a_deployment_without_senders_refuses_every_command(pki: dict, tmp_path: Path) -> None:
    """With a CA to check by (a deployment's TLS) and no senders named, the servo takes no command at all,
    not anyone's; without a CA (the loopback demo) it takes every command."""
    ours = make_certs(tmp_path / "pki", ["operator1"])
    zenoh_config = tmp_path / "servo.json5"
    zenoh_config.write_text(
        f'{{"transport": {{"link": {{"tls": {{"root_ca_certificate": "{ours.ca_cert}"}}}}}}}}'
    )
    verifier = verifier_for((), None, str(zenoh_config), field="servo", refuse_without_senders=True)
    assert verifier is not None
    data = payload()
    signed = CommandSigner(*ours.hosts["operator1"]).attachment(KEY, data)
    assert refusal(verifier, KEY, data, signed) == "unexpected_sender"
    assert verifier_for((), None, None, field="servo", refuse_without_senders=True) is None
