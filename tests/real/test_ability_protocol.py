"""The Ability Hand codec against PSYONIC's own package (reference bytes in fixtures/, produced by
make_ability_hand_packets.py with ability-hand 0.2.2) and against the protocol's documented rules."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from crosshand.real.drivers import ability_protocol as P

CASES = json.loads((Path(__file__).parent / "fixtures" / "ability_hand_packets.json").read_text())["cases"]


@pytest.mark.parametrize("mode", ["position", "velocity", "current", "duty"])
def test_commands_match_the_reference_encoder_byte_for_byte(mode):
    for case in CASES[mode]:
        assert P.encode_command(mode, case["values"], case["reply"]).hex() == case["bytes"], case["values"]


def test_the_fixtures_exercise_byte_stuffing():
    stuffed = [bytes.fromhex(c["bytes"]) for c in CASES["position"]]
    assert any(P.ESCAPE in s[1:-1] for s in stuffed)  # some body byte was 0x7E or 0x7D


def test_documented_frame_rules():
    frame = P.encode_command("position", [30.0, 45.5, 60.25, 90.0, 100.0, -80.0], 2)
    assert frame[0] == frame[-1] == P.FRAME and P.FRAME not in frame[1:-1]
    (body,) = P.Unstuffer().feed(frame)
    assert body[0] == P.ADDRESS and body[1] == 0x12 and len(body) == 2 + 12 + 1
    assert sum(body) % 256 == 0  # the checksum makes the bytes sum to 0 mod 256
    # position: deg * 32767 / 150 truncated toward zero, little-endian int16
    assert int.from_bytes(body[2:4], "little", signed=True) == int(30.0 * 32767 / 150)
    assert int.from_bytes(body[12:14], "little", signed=True) == -int(80.0 * 32767 / 150)


@pytest.mark.parametrize("case", CASES["parsed"], ids=lambda c: f"variant{c['variant']}")
def test_replies_parse_as_the_reference_parser_reads_them(case):
    """Random frames of each variant, stuffed and decoded by the package: the same numbers here.
    Both compute raw * constant in float64 with the constant formed differently (150 / 32767 vs
    1 / (32767 / 150)): a few roundings of values up to 150, so atol = 8 eps * 150."""
    (frame,) = P.Unstuffer().feed(b"\x00" + bytes.fromhex(case["bytes"]))  # a stray RS485 zero first
    r = P.parse_reply(frame)
    atol = 8 * np.finfo(float).eps * 150
    assert r.variant == case["variant"] and r.status == case["status"]
    np.testing.assert_allclose(r.position, case["pos"], rtol=0, atol=atol)
    if case["variant"] in (0, 2):
        np.testing.assert_allclose(r.current, case["cur"], rtol=0, atol=atol)
    if case["variant"] in (1, 2):
        np.testing.assert_allclose(r.velocity, case["vel"], rtol=0, atol=atol)
    if case["variant"] in (0, 1):
        # the package converts the 12-bit counts D to a force estimate; applied to our raw counts
        D = r.touch.astype(float)
        with np.errstate(divide="ignore"):
            force = np.where(D != 0, 121591.0 / (33000.0 / (D * 3.3 / 4096.0) + 10000) + 0.878894, 0.0)
        np.testing.assert_allclose(force, case["fsr"], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", [c for c in CASES["reply"] if c["mode"] != 3], ids=lambda c: f"mode{c['mode']}")
def test_reply_encoder_matches_the_reference_generator(case):
    """The package's simulated-hand replies of variant 2 (its variants 0, 1 omit the touch bytes)."""
    mode = ("position", "velocity", "duty")[case["mode"]]  # its 4th, READ (0xA0), answers no command
    vel = np.asarray(case["vel"], float) / 4  # the generator writes command units; the reply unit is a quarter
    frame = P.encode_reply(case["reply"], case["pos"], case["cur"], vel, status=0, mode=mode)
    assert frame.hex() == case["bytes"]
    r = P.parse_reply(P.Unstuffer().feed(frame)[0])
    np.testing.assert_allclose(r.position, case["pos"], atol=150 / 32767)  # truncation: under one unit


def test_round_trip_and_corruption():
    touch = np.arange(30) * 131 % 4096
    frame = P.encode_reply(0, [10, 20, 30, 40, 50, -60], [0.1] * 6, touch=touch, status=3)
    (body,) = P.Unstuffer().feed(frame)
    r = P.parse_reply(body)
    np.testing.assert_array_equal(r.touch, touch)
    assert r.status == 3
    bad = bytearray(body)
    bad[5] ^= 0x01
    with pytest.raises(P.ProtocolError, match="checksum"):
        P.parse_reply(bytes(bad))
    with pytest.raises(P.ProtocolError, match="6 finite values"):
        P.encode_command("position", [0.0] * 5)
    # a stream split anywhere gives the same frames
    stream = frame + P.encode_command("velocity", [1, 2, 3, 4, 5, 6])
    u = P.Unstuffer()
    frames = [f for i in range(0, len(stream), 7) for f in u.feed(stream[i:i + 7])]
    assert frames[0] == body and len(frames) == 2
