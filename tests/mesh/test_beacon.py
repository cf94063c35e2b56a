"""Beacon wire format and filter: trusted beacons become sightings, everything else is dropped and
counted (wrong version, malformed, oversized, another fleet, untrusted id, wrong key, replayed)."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qbotd.config.fleet import load_fleet_config
from qbotd.core.errors import ConfigError
from qbotd.mesh import keys
from qbotd.mesh.beacon import BEACON_VERSION, Beacon, BeaconFilter, encode_beacon

KEY_A = b"rq:rM>}U?@Lns47E1%kR.o@n%FcmmsL/@{H8]yf7"
KEY_B = b"Yne@$w-vo<fVvi]a<NY6T1ed:M$fCG*[IaLV{hID"


def _beacon(robot: str = "qbot2", key: bytes = KEY_B, seq: int = 1, boot: int = 9, pub_port: int = 6000,
            **kw: object) -> Beacon:
    fields: dict[str, object] = dict(
        version=BEACON_VERSION, fleet="lab", robot_id=robot, boot_id=boot, seq=seq,
        pub=f"tcp://127.0.0.1:{pub_port}", router="tcp://127.0.0.1:7000", public_key=key.decode(),
    )
    fields.update(kw)
    return Beacon(**fields)  # type: ignore[arg-type]


def _filter() -> BeaconFilter:
    return BeaconFilter("lab", "qbot1", {"qbot1": KEY_A, "qbot2": KEY_B})


def test_trusted_beacon_is_a_sighting_then_only_moves_are() -> None:
    f = _filter()
    first = f.accept(encode_beacon(_beacon(seq=1)), "127.0.0.1")
    assert first is not None and first.new and first.pub == "tcp://127.0.0.1:6000"
    assert f.accept(encode_beacon(_beacon(seq=2)), "127.0.0.1") is None  # same endpoints: nothing to do
    assert f.accept(encode_beacon(_beacon(seq=2, pub_port=6001)), "127.0.0.1") is None  # replayed seq
    assert f.dropped == {"out_of_order": 1}
    moved = f.accept(encode_beacon(_beacon(seq=1, boot=10, pub_port=6001)), "127.0.0.1")  # restarted
    assert moved is not None and moved.moved and not moved.new and moved.pub.endswith(":6001")
    assert f.accepted == 3


def test_every_bad_beacon_is_dropped_for_its_reason() -> None:
    f = _filter()
    bad = {
        "version": encode_beacon(_beacon(version=BEACON_VERSION + 1)),
        "fleet": encode_beacon(_beacon(fleet="other")),
        "untrusted": encode_beacon(_beacon(robot="qbot9")),
        "wrong_key": encode_beacon(_beacon(key=KEY_A)),  # qbot2's id with qbot1's key
        "oversized": encode_beacon(_beacon()) + bytes(600),
        "malformed": encode_beacon(_beacon(pub="inproc://x")),
    }
    for payload in bad.values():
        assert f.accept(payload, "127.0.0.1") is None
    assert f.accept(b"\x93\xa6beacon\x01", "127.0.0.1") is None  # truncated
    assert f.accept(b"\x91" * 400 + b"\xc0", "127.0.0.1") is None  # nested deeper than the recursion limit
    assert f.dropped == {reason: 1 for reason in bad} | {"malformed": 3}
    assert f.accepted == 0 and not f.known


def test_own_beacons_are_not_drops_and_plain_mode_trusts_any_id() -> None:
    f = _filter()
    assert f.accept(encode_beacon(_beacon(robot="qbot1", key=KEY_A)), "127.0.0.1") is None
    assert f.own == 1 and f.dropped_total == 0
    plain = BeaconFilter("lab", "qbot1", None, max_robots=2)
    for i in range(3):
        plain.accept(encode_beacon(_beacon(robot=f"r{i}", key=b"")), "127.0.0.1")
    assert set(plain.known) == {"r0", "r1"} and plain.dropped == {"too_many": 1}


def test_an_any_address_endpoint_takes_the_senders_address() -> None:
    f = _filter()
    s = f.accept(encode_beacon(_beacon(pub="tcp://0.0.0.0:6000", router="tcp://*:7000")), "192.0.2.7")
    assert s is not None and s.pub == "tcp://192.0.2.7:6000" and s.router == "tcp://192.0.2.7:7000"


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=700), st.builds(
    lambda b, i, x: (b[:i] + bytes([x]) + b[i + 1:]),
    st.just(encode_beacon(_beacon())), st.integers(0, 150), st.integers(0, 255)))))
def test_random_and_mutated_datagrams_never_raise_and_are_all_accounted(payloads: list[bytes]) -> None:
    f = _filter()
    for p in payloads:
        f.accept(p, "127.0.0.1")
    assert f.accepted + f.dropped_total + f.own == len(payloads)


def test_keys_dir_extends_trust_only_with_discovery(tmp_path: Path) -> None:
    path = tmp_path / "fleet.toml"
    text = '[[robots]]\nid = "qbot1"\npub = "tcp://127.0.0.1:*"\nrouter = "tcp://127.0.0.1:*"\n'
    path.write_text("[discovery]\nenabled = true\n" + text)
    keys.generate(tmp_path / "keys", ["qbot1", "qbot2"])
    (tmp_path / "keys" / "NotAnId.key").write_text("ignored: not a robot id\n")
    fleet = load_fleet_config(path)
    assert set(keys.trusted_keys(fleet, tmp_path / "keys")) == {"qbot1", "qbot2"}
    assert set(keys.trusted_keys(msgspec.structs.replace(
        fleet, discovery=msgspec.structs.replace(fleet.discovery, enabled=False)), tmp_path / "keys")) == {"qbot1"}
    (tmp_path / "keys" / "qbot3.key").write_bytes((tmp_path / "keys" / "qbot2.key").read_bytes())
    with pytest.raises(ConfigError, match="same public key"):
        keys.trusted_keys(fleet, tmp_path / "keys")


def test_config_refuses_wildcards_without_discovery_and_plain_discovery_without_the_flag(tmp_path: Path) -> None:
    path = tmp_path / "fleet.toml"
    robot = '[[robots]]\nid = "qbot1"\npub = "tcp://127.0.0.1:*"\nrouter = "tcp://127.0.0.1:*"\n'
    path.write_text(robot)
    with pytest.raises(ConfigError, match="discovery"):
        load_fleet_config(path)
    path.write_text('[mesh]\nsecurity = "plain"\n[discovery]\nenabled = true\n' + robot)
    with pytest.raises(ConfigError, match="allow_plain"):
        load_fleet_config(path)
    path.write_text('[mesh]\nsecurity = "plain"\n[discovery]\nenabled = true\nallow_plain = true\n' + robot)
    assert load_fleet_config(path).discovery.allow_plain
    path.write_text('[discovery]\nenabled = true\naddress = "239.300.1.1"\n' + robot)
    with pytest.raises(ConfigError, match="discovery.address"):
        load_fleet_config(path)


def test_our_own_id_with_another_key_is_a_forgery_not_our_echo() -> None:
    f = _filter()
    assert f.accept(encode_beacon(_beacon(robot="qbot1", key=KEY_B)), "127.0.0.1") is None
    assert f.dropped == {"wrong_key": 1} and f.own == 0


def test_keys_generate_names_unlisted_robots_only_with_discovery(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from qbotd.cli import main

    path = tmp_path / "fleet.toml"
    robot = '[[robots]]\nid = "qbot1"\npub = "tcp://127.0.0.1:5999"\nrouter = "tcp://127.0.0.1:5998"\n'
    path.write_text(robot)
    assert main(["keys", "generate", "--fleet", str(path), "--robot", "qbot7"]) != 0
    assert "not in" in capsys.readouterr().err
    path.write_text("[discovery]\nenabled = true\n" + robot)
    assert main(["keys", "generate", "--fleet", str(path), "--robot", "qbot7"]) == 0
    assert (tmp_path / "keys" / "qbot7.key_secret").is_file()


def test_keys_generate_refuses_a_non_id_and_reports_an_unwritable_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from qbotd.cli import main

    path = tmp_path / "fleet.toml"
    path.write_text('[discovery]\nenabled = true\n[[robots]]\nid = "qbot1"\npub = "tcp://127.0.0.1:5999"\nrouter = "tcp://127.0.0.1:5998"\n')
    # An unlisted id names the key files: "../escape" would write next to fleet.toml, outside keys/.
    assert main(["keys", "generate", "--fleet", str(path), "--robot", "../escape"]) == 2
    assert "not a robot id" in capsys.readouterr().err
    assert not list(tmp_path.rglob("escape*"))
    (tmp_path / "file").write_text("a file where the key directory should go")
    assert main(["keys", "generate", "--fleet", str(path), "--out", str(tmp_path / "file" / "keys")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"qbotd: error: {tmp_path / 'file' / 'keys'}: cannot write keys") and "\n" not in err
