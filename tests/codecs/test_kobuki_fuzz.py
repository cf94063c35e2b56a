"""Property tests of the framing parser and decoders: hostile bytes in, no exception out."""

from __future__ import annotations

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from qbotd.codecs import kobuki as p

SETTINGS = settings(max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def basic_packets(draw: st.DrawFn) -> bytes:
    u16 = st.integers(0, 0xFFFF)
    u8 = st.integers(0, 255)
    basic = p.BasicSensorData(
        draw(u16), draw(st.integers(0, 7)), draw(st.integers(0, 3)), draw(st.integers(0, 7)),
        draw(u16), draw(u16), draw(st.integers(-128, 127)), draw(st.integers(-128, 127)),
        draw(st.integers(0, 7)), draw(st.sampled_from([0, 2, 6, 18, 22])), draw(u8), draw(st.integers(0, 3)),
    )
    parts = [p.encode_basic(basic)]
    if draw(st.booleans()):
        parts.append(p.encode_inertial(p.Inertial(draw(st.integers(-18000, 18000)), draw(st.integers(-32768, 32767)))))
    if draw(st.booleans()):
        parts.append(p.sub_payload(draw(st.integers(40, 255)), draw(st.binary(max_size=20))))
    return p.frame(b"".join(parts))


def _feed_in_chunks(parser: p.PacketParser, data: bytes, cuts: list[int]) -> list[bytes]:
    out: list[bytes] = []
    start = 0
    for cut in sorted(c % (len(data) + 1) for c in cuts):
        out.extend(parser.feed(data[start:cut]))
        start = max(start, cut)
    out.extend(parser.feed(data[start:]))
    return out


@SETTINGS
@given(st.binary(max_size=2000), st.lists(st.integers(0, 4000), max_size=10))
def test_random_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    parser = p.PacketParser()
    for payload in _feed_in_chunks(parser, data, cuts):
        # whatever it accepts really is a checksum-valid frame of the input and decodes cleanly
        assert p.frame(payload) in data
        p.decode_feedback(payload)
        p.decode_commands(payload)
    assert parser.pending <= p.MAX_PAYLOAD + 4


@SETTINGS
@given(st.binary(max_size=300))
def test_decoders_never_raise_on_any_payload(payload: bytes) -> None:
    fb = p.decode_feedback(payload)
    assert isinstance(fb.unknown, list)
    p.decode_commands(payload)


def _noise(data: bytes) -> bytes:
    """Noise that cannot start a frame (no ``AA`` byte)."""
    return data.replace(b"\xaa", b"\xab")


@SETTINGS
@given(
    st.lists(st.tuples(st.binary(max_size=60), basic_packets()), min_size=1, max_size=8),
    st.binary(max_size=60),
    st.lists(st.integers(0, 2000), max_size=8),
)
def test_every_valid_packet_in_noise_is_found(
    pieces: list[tuple[bytes, bytes]], tail: bytes, cuts: list[int]
) -> None:
    stream = b"".join(_noise(noise) + packet for noise, packet in pieces) + _noise(tail)
    parser = p.PacketParser()
    found = _feed_in_chunks(parser, stream, cuts)
    assert [p.frame(x) for x in found] == [packet for _, packet in pieces]


@st.composite
def corruptions(draw: st.DrawFn) -> bytes:
    """A damaged packet: truncated, checksum flipped, length changed, or a bare fake header."""
    packet = draw(basic_packets())
    kind = draw(st.sampled_from(["truncate", "checksum", "length", "header"]))
    if kind == "truncate":
        return packet[: draw(st.integers(1, len(packet) - 1))]
    if kind == "checksum":
        return packet[:-1] + bytes((packet[-1] ^ draw(st.integers(1, 255)),))
    if kind == "length":
        new_len = draw(st.integers(0, 255).filter(lambda n: n != packet[2]))
        return packet[:2] + bytes((new_len,)) + packet[3:]
    return b"\xaa\x55" + bytes((draw(st.integers(0, 255)),))


_ZEROS_29 = b"\xaaU\x1a\x01\x0f" + bytes(15) + b"\x04\x07" + bytes(7) + b"\x17"
_GOOD_17 = b"\xaaU\x11\x01\x0f" + bytes(15) + b"\x1f"


@SETTINGS
@given(st.lists(st.tuples(corruptions(), basic_packets()), min_size=1, max_size=6), st.lists(st.integers(0, 2000), max_size=6))
@example(  # found in CI: one false frame (LEN 0xe2, all zeros, checksum and structure valid) swallows three packets
    pieces=[
        (b"\xaa", _ZEROS_29),
        (b"\xaaU\xe2" + _ZEROS_29[3:], _GOOD_17),
        (_GOOD_17[:-1] + b"\x97", _GOOD_17),
        (_GOOD_17[:-1] + b"\x90", _GOOD_17),
    ],
    cuts=[],
)
def test_packets_after_corrupted_ones_are_found(pieces: list[tuple[bytes, bytes]], cuts: list[int]) -> None:
    """Truncated/corrupted packets before good ones: every emitted frame is a real substring, and
    each good packet is found unless a false frame that passed checksum *and* structure overlapped it.

    A false header holds the bytes behind it until its LEN+1 bytes have arrived, so the stream goes
    on after the last packet (the base streams continuously) with 260 bytes of idle line."""
    stream = b""
    spans: list[tuple[int, int]] = []
    for bad, good in pieces:
        stream += bad
        spans.append((len(stream), len(stream) + len(good)))
        stream += good
    stream += b"\x00" * 260
    parser = p.PacketParser()
    found = [p.frame(x) for x in _feed_in_chunks(parser, stream, cuts)]
    goods = [good for _, good in pieces]
    assert all(frame in stream for frame in found)
    false_frames = [f for f in found if f not in goods]
    false_spans = [
        (i, i + len(f)) for f in false_frames for i in range(len(stream)) if stream.startswith(f, i)
    ]
    # a good packet can only go missing if a false frame that overlaps it was accepted instead
    for (start, end), good in zip(spans, goods):
        if good not in found:
            assert any(a < end and start < b for a, b in false_spans), (good.hex(), [f.hex() for f in false_frames])
