"""The Kobuki codec against the reference byte fixtures, plus framing and decoding edge cases."""

from __future__ import annotations

import struct

import pytest

from qbotd.codecs import kobuki as p

B_FIXTURE = 0.23

VELOCITY_FIXTURES = [
    ("stop", 0.0, 0.0, "aa550601040000000003"),
    ("v=0.2", 0.2, 0.0, "aa55060104c8000000cb"),
    ("v=-0.2", -0.2, 0.0, "aa5506010438ff0000c4"),
    ("w=+1", 0.0, 1.0, "aa550601047300010071"),
    ("w=-1", 0.0, -1.0, "aa550601048dff010070"),
    ("v=0.2,w=0.5", 0.2, 0.5, "aa550601040101900192"),
]


@pytest.mark.parametrize(("name", "v", "w", "expected"), VELOCITY_FIXTURES, ids=[f[0] for f in VELOCITY_FIXTURES])
def test_base_control_fixtures_are_byte_exact(name: str, v: float, w: float, expected: str) -> None:
    assert p.velocity_packet(v, w, B_FIXTURE).hex() == expected


def test_other_command_fixtures_are_byte_exact() -> None:
    assert p.command_packet(p.sound_sequence(p.SoundSequence.ON)).hex() == "aa550304010006"
    flags = p.RequestExtra.HARDWARE_VERSION | p.RequestExtra.FIRMWARE_VERSION | p.RequestExtra.UNIQUE_ID
    assert p.command_packet(p.request_extra(flags)).hex() == "aa550409020b0004"
    assert p.command_packet(p.gp_output(0x00F0)).hex() == "aa55040c02f000fa"


def test_conversion_rules() -> None:
    # R = 1000 v / ω; R > 0 → speed = (R + 1000 b/2) ω
    assert p.velocity_to_speed_radius(0.2, 0.5, 0.23) == (int((400 + 115) * 0.5), 400)
    # R < 0 → speed = (R − 1000 b/2) ω
    assert p.velocity_to_speed_radius(0.2, -0.5, 0.23) == (int((-400 - 115) * -0.5), -400)
    # |R| ≤ 1 → turn in place
    assert p.velocity_to_speed_radius(0.0005, 1.0, 0.23) == (115, 1)
    # b from the caller, not a constant
    assert p.velocity_to_speed_radius(0.0, 1.0, 0.235) == (117, 1)
    # radius beyond int16 is sent as straight, not wrapped into a turn
    assert p.velocity_to_speed_radius(0.5, 0.001, 0.23) == (500, 0)
    assert p.velocity_to_speed_radius(float("nan"), 0.0, 0.23) == (0, 0)


# the last two: |R| = 1.4 and 1.7 mm, which truncate to the turn-in-place code (a slow reverse
# while turning: the wrong spin direction when sent as radius -1 with the arc formula's speed)
@pytest.mark.parametrize(("v", "w"), [(0.3, 0.0), (0.0, 1.2), (0.0, -2.0), (0.25, 0.8), (-0.2, 0.6), (0.4, -1.5),
                                     (-0.001, 0.7), (0.0015, -0.9)])
def test_firmware_inverse_recovers_body_velocity(v: float, w: float) -> None:
    from qbotd.core.kinematics import wheels_to_body

    speed, radius = p.velocity_to_speed_radius(v, w, p.FIRMWARE_WHEEL_BASE_M)
    left, right = p.speed_radius_to_wheels(speed, radius)
    v2, w2 = wheels_to_body(left, right, p.FIRMWARE_WHEEL_BASE_M)
    assert v2 == pytest.approx(v, abs=2e-3)
    assert w2 == pytest.approx(w, abs=2e-2)


def test_every_command_encoder_round_trips() -> None:
    payload = b"".join(
        [
            p.base_control(-123, 456),
            p.sound(440.0, 100),
            p.sound_sequence(p.SoundSequence.ERROR),
            p.request_extra(p.RequestExtra.UNIQUE_ID),
            p.gp_output(p.GpOutput.LED1_GREEN | p.GpOutput.POWER_5V),
            p.set_controller_gain(True, 100.0, 0.1, 2.0),
            p.get_controller_gain(),
        ]
    )
    commands, skipped = p.decode_commands(payload)
    assert skipped == []
    assert commands == [
        p.BaseControl(-123, 456),
        p.Sound(int(1 / (440.0 * 0.00000275)), 100),
        p.SoundSequenceCommand(4),
        p.RequestExtraCommand(0x08),
        p.GpOutputCommand(0x0220),
        p.SetControllerGain(1, 100_000, 100, 2_000),
        p.GetControllerGain(),
    ]
    assert len(p.set_controller_gain(False, 1, 1, 1)) == 2 + 13
    assert isinstance(commands[1], p.Sound) and commands[1].frequency_hz == pytest.approx(440.0, rel=1e-3)


def _all_feedback() -> tuple[bytes, p.Feedback]:
    basic = p.BasicSensorData(65530, 0x02, 0x01, 0x04, 65535, 3, -10, 12, 0x01, 22, 163, 0x02)
    expected = p.Feedback(
        basic=basic,
        docking_ir=p.DockingIr(1, 2, 3),
        inertial=p.Inertial(-9000, 150),
        cliff=p.CliffAdc(100, 2000, 4095),
        current=p.Current(12, 34),
        hardware_version=p.Version("hardware", 1, 0, 4),
        firmware_version=p.Version("firmware", 1, 2, 0),
        raw_gyro=p.RawGyro(7, ((1, -2, 3), (-4, 5, -6), (7, 8, 9))),
        gp_input=p.GpInput(0x000F, (1, 2, 3, 4095)),
        unique_id=p.UniqueId(97713968, 842422349, 1361260615),
        controller_info=p.ControllerInfo(1, 100_000, 100, 2_000),
    )
    assert expected.docking_ir and expected.inertial and expected.cliff and expected.current
    assert expected.hardware_version and expected.firmware_version and expected.raw_gyro
    assert expected.gp_input and expected.unique_id and expected.controller_info
    payload = b"".join(
        [
            p.encode_basic(basic),
            p.encode_docking_ir(expected.docking_ir),
            p.encode_inertial(expected.inertial),
            p.encode_cliff(expected.cliff),
            p.encode_current(expected.current),
            p.encode_version(expected.hardware_version),
            p.encode_version(expected.firmware_version),
            p.encode_raw_gyro(expected.raw_gyro),
            p.encode_gp_input(expected.gp_input),
            p.encode_unique_id(expected.unique_id),
            p.encode_controller_info(expected.controller_info),
        ]
    )
    return payload, expected


def test_every_feedback_sub_payload_decodes() -> None:
    payload, expected = _all_feedback()
    assert p.decode_feedback(payload) == expected
    assert str(expected.firmware_version) == "1.2.0"
    assert str(expected.unique_id) == "97713968-842422349-1361260615"
    assert expected.basic is not None and expected.basic.battery_v == pytest.approx(16.3)


def test_feedback_layouts_match_the_table() -> None:
    payload, _ = _all_feedback()
    lengths = {sub_id: len(data) for sub_id, data in p.iter_sub_payloads(payload)}
    assert lengths == {1: 15, 3: 3, 4: 7, 5: 6, 6: 2, 10: 4, 11: 4, 13: 2 + 6 * 3, 16: 16, 19: 12, 21: 13}
    # version bytes are patch, minor, major, 0
    assert p.encode_version(p.Version("firmware", 1, 2, 3))[2:] == bytes((3, 2, 1, 0))
    # inertial: int16 angle, int16 rate, 3 unused
    assert p.encode_inertial(p.Inertial(-1, 2))[2:] == struct.pack("<hh", -1, 2) + b"\0\0\0"


def test_unknown_sub_payloads_are_skipped_by_length_and_bad_lengths_reported() -> None:
    basic = p.encode_basic(p.BasicSensorData(1, 0, 0, 0, 2, 3, 0, 0, 0, 0, 160, 0))
    unknown = bytes((0x42, 5)) + b"\xaa\x55\x01\x02\x03"
    short_inertial = bytes((4, 3, 1, 2, 3))
    fb = p.decode_feedback(unknown + basic + short_inertial)
    assert fb.basic is not None and fb.basic.left_encoder == 2
    assert fb.unknown == [0x42]
    assert fb.malformed == [4]
    assert fb.inertial is None


def test_truncated_trailing_sub_payload_is_reported_not_raised() -> None:
    basic = p.encode_basic(p.BasicSensorData(1, 0, 0, 0, 2, 3, 0, 0, 0, 0, 160, 0))
    fb = p.decode_feedback(basic + bytes((4, 7, 1)))
    assert fb.basic is not None
    assert -1 in fb.malformed


def test_parser_handles_every_chunking() -> None:
    packets = [p.velocity_packet(0.1 * k, 0.0, 0.23) for k in range(5)]
    stream = b"".join(packets)
    parser = p.PacketParser()
    out: list[bytes] = []
    for byte in stream:
        out.extend(parser.feed(bytes((byte,))))
    assert [p.frame(x) for x in out] == packets
    assert parser.pending == 0


def test_header_pair_inside_data_does_not_split_the_packet() -> None:
    # encoder value 0x55AA little-endian is "aa 55" inside the payload
    basic = p.BasicSensorData(0x55AA, 0, 0, 0, 0x55AA, 0xAA55, 0, 0, 0, 0, 0xAA, 0)
    packet = p.frame(p.encode_basic(basic))
    assert packet.count(p.HEADER) >= 3
    parser = p.PacketParser()
    payloads = parser.feed(packet + packet)
    assert len(payloads) == 2
    decoded = p.decode_feedback(payloads[0]).basic
    assert decoded == basic
    assert parser.stats.checksum_errors == 0


def test_bad_checksum_drops_one_byte_and_finds_the_packet_inside() -> None:
    good = p.velocity_packet(0.2, 0.5, 0.23)
    # a false header whose LEN swallows the real packet: checksum fails → drop one byte → resync
    false_start = b"\xaa\x55\x0a"
    parser = p.PacketParser()
    out = parser.feed(false_start + good + b"\x00" * 3)
    assert out == [good[3:-1]]
    assert parser.stats.checksum_errors == 1


def test_corrupted_packet_is_rejected_and_the_next_one_found() -> None:
    good = p.velocity_packet(0.2, 0.0, 0.23)
    bad = bytearray(good)
    bad[5] ^= 0x10
    parser = p.PacketParser()
    assert parser.feed(bytes(bad) + good) == [good[3:-1]]
    assert parser.stats.checksum_errors == 1


def test_garbage_alone_keeps_memory_bounded() -> None:
    parser = p.PacketParser()
    for _ in range(100):
        assert parser.feed(bytes(range(256)) * 4) == []
    assert parser.pending <= p.MAX_PAYLOAD + 4


def test_simulated_default_feedback_packet_has_the_reference_shape() -> None:
    from qbotd.worldio.kobuki_pty import SimulatedKobuki

    sim = SimulatedKobuki()
    packet = sim.feedback_packet()
    assert packet[:5] == bytes.fromhex("aa554d010f")
    assert len(packet) == 3 + 77 + 1
    ids = [sub_id for sub_id, _ in p.iter_sub_payloads(packet[3:-1])]
    assert ids == [1, 3, 4, 5, 6, 13, 16]
