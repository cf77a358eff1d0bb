"""The PSYONIC Ability Hand's serial protocol (UART, byte stuffing enabled), encoder and parser.

Written from PSYONIC's published API (the Ability Hand API document, its section on byte
stuffing, and the behaviour of their `ability-hand` 0.2.2 package); tested byte for byte against
that package's output (tests/real/fixtures/ability_hand_packets.json). That package cannot be a
dependency here: it pins matplotlib <= 3.10.0 against this project's 3.11.

Command frame (before stuffing), little-endian:
    address (0x50) | header = mode | reply variant | 6 x int16 | checksum
    mode: 0x10 position (deg * 32767 / 150), 0x20 velocity (deg/s * 32767 / 3000),
          0x30 current (A * 620.606079), 0x40 duty (% mapped to +-3546); values are cast to int16
          by truncation toward zero; position and velocity saturate at +-32767, duty at +-100 %.
    reply variant 0..2 selects the hand's reply (below).
    checksum: the two's complement of the byte sum, (-sum) & 0xFF, so all bytes sum to 0 mod 256.
Motor order: index, middle, ring, pinky, thumb flexor, thumb rotator (the rotator's angles are
negative).
Byte stuffing (PPP-like): the frame is enclosed in 0x7E; a data byte equal to 0x7E or 0x7D is sent
as 0x7D followed by the byte XOR 0x20.
Reply (unstuffed, checksum last): header byte (its low nibble = the variant), then
    variant 0: 6 x (position int16, current int16), 30 touch sensors as 12-bit values packed two in
               three bytes, one status byte          (71 bytes + checksum)
    variant 1: as 0 with velocity instead of current (71 bytes + checksum)
    variant 2: 6 x (position, current), 6 x velocity int16, status byte (38 bytes + checksum)
    reply velocities are in units of 3000 / 32767 / 4 deg/s (a quarter of the command's unit).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from crosshand.core.errors import CrosshandError

ADDRESS = 0x50
FRAME, ESCAPE, XOR = 0x7E, 0x7D, 0x20
MODES = {"position": 0x10, "velocity": 0x20, "current": 0x30, "duty": 0x40}
POSITION_UNITS_PER_DEG = 32767 / 150
VELOCITY_UNITS_PER_DEG_S = 32767 / 3000
CURRENT_UNITS_PER_A = 620.606079
DUTY_UNITS_PER_PERCENT = 3546 / 100
INT16_LIMIT = 32767
N_MOTORS = 6
N_TOUCH = 30
REPLY_LENGTHS = {0: 71, 1: 71, 2: 38}  # without the checksum


class ProtocolError(CrosshandError, ValueError):
    """A malformed, truncated or corrupted Ability Hand frame."""


def checksum(body: bytes) -> int:
    return (-sum(body)) & 0xFF


def stuff(body: bytes) -> bytes:
    out = bytearray([FRAME])
    for b in body:
        if b in (FRAME, ESCAPE):
            out += bytes([ESCAPE, b ^ XOR])
        else:
            out.append(b)
    out.append(FRAME)
    return bytes(out)


class Unstuffer:
    """Stateful frame splitter for the byte stream from the hand: feed() any chunk, get the complete
    unstuffed frames in it (their checksum still attached). Bytes before the first 0x7E and empty
    or one-byte frames (an RS485 adapter's stray zero between two 0x7E) are dropped."""

    def __init__(self, max_length: int = 512):
        self.max_length = max_length
        self._buf = bytearray()
        self._escaped = False
        self._in_frame = False

    def feed(self, data: bytes) -> list[bytes]:
        frames = []
        for b in data:
            if b == FRAME:
                if self._in_frame and len(self._buf) > 2:
                    frames.append(bytes(self._buf))
                self._buf.clear()
                self._escaped = False
                self._in_frame = True
                continue
            if not self._in_frame:
                continue
            if b == ESCAPE:
                self._escaped = True
                continue
            if self._escaped:
                b ^= XOR
                self._escaped = False
            if len(self._buf) >= self.max_length:  # runaway frame: resynchronise on the next 0x7E
                self._buf.clear()
                self._in_frame = False
                continue
            self._buf.append(b)
        return frames


def _int16(values: np.ndarray, scale: float, limit: float | None) -> list[int]:
    raw = np.asarray(values, dtype=np.float64) * scale
    if limit is not None:
        raw = np.clip(raw, -limit, limit)
    raw = np.clip(raw, -INT16_LIMIT - 1, INT16_LIMIT)
    return [int(v) for v in np.trunc(raw)]


def encode_command(mode: str, values: Sequence[float], reply_variant: int = 0, address: int = ADDRESS) -> bytes:
    """A stuffed command frame for 6 motor values (deg, deg/s, A or %; see the module doc)."""
    if mode not in MODES:
        raise ProtocolError(f"Ability Hand mode {mode!r}: choose one of {', '.join(MODES)}")
    if reply_variant not in REPLY_LENGTHS:
        raise ProtocolError(f"Ability Hand reply variant {reply_variant}: choose 0, 1 or 2")
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (N_MOTORS,) or not np.all(np.isfinite(v)):
        raise ProtocolError(f"Ability Hand commands need {N_MOTORS} finite values, got {v.tolist()}")
    if mode == "position":
        ints = _int16(v, POSITION_UNITS_PER_DEG, INT16_LIMIT)
    elif mode == "velocity":
        ints = _int16(v, VELOCITY_UNITS_PER_DEG_S, INT16_LIMIT)
    elif mode == "current":
        ints = _int16(v, CURRENT_UNITS_PER_A, None)
    else:
        ints = _int16(np.clip(v, -100.0, 100.0), DUTY_UNITS_PER_PERCENT, None)
    body = struct.pack("<BB6h", address, MODES[mode] | reply_variant, *ints)
    return stuff(body + bytes([checksum(body)]))


@dataclass
class HandReply:
    variant: int
    position: np.ndarray                      # [6] deg
    current: np.ndarray | None = None         # [6] A (variants 0, 2)
    velocity: np.ndarray | None = None        # [6] deg/s (variants 1, 2)
    touch: np.ndarray | None = None           # [30] raw 12-bit counts (variants 0, 1)
    status: int = 0                           # the hand's hot/cold (collision) status byte
    raw: bytes = field(default=b"", repr=False)


def parse_reply(frame: bytes) -> HandReply:
    """An unstuffed reply frame (checksum last) -> HandReply; ProtocolError if it is not one."""
    if len(frame) < 2:
        raise ProtocolError(f"Ability Hand reply of {len(frame)} bytes is too short")
    body, chk = frame[:-1], frame[-1]
    if checksum(body) != chk:
        raise ProtocolError(f"Ability Hand reply checksum {chk:#04x}, expected {checksum(body):#04x}")
    variant = body[0] & 0x0F
    if variant not in REPLY_LENGTHS:
        raise ProtocolError(f"Ability Hand reply variant {variant} (header {body[0]:#04x}) is unknown")
    if len(body) != REPLY_LENGTHS[variant]:
        raise ProtocolError(f"Ability Hand reply variant {variant} has {len(body)} bytes, expected "
                            f"{REPLY_LENGTHS[variant]}")
    pairs = np.array(struct.unpack("<12h", body[1:25]), dtype=np.float64).reshape(6, 2)
    position = pairs[:, 0] / POSITION_UNITS_PER_DEG
    second = pairs[:, 1]
    vel_unit = 1.0 / VELOCITY_UNITS_PER_DEG_S / 4.0
    if variant == 2:
        vel = np.array(struct.unpack("<6h", body[25:37]), dtype=np.float64) * vel_unit
        return HandReply(2, position, current=second / CURRENT_UNITS_PER_A, velocity=vel, status=body[37],
                         raw=bytes(frame))
    packed = body[25:70]
    touch = np.empty(N_TOUCH, dtype=np.int64)
    for k in range(N_TOUCH // 2):  # two 12-bit values in three bytes, low nibble first
        b0, b1, b2 = packed[3 * k], packed[3 * k + 1], packed[3 * k + 2]
        touch[2 * k] = b0 | ((b1 & 0x0F) << 8)
        touch[2 * k + 1] = (b1 >> 4) | (b2 << 4)
    if variant == 0:
        return HandReply(0, position, current=second / CURRENT_UNITS_PER_A, touch=touch, status=body[70],
                         raw=bytes(frame))
    return HandReply(1, position, velocity=second * vel_unit, touch=touch, status=body[70], raw=bytes(frame))


def encode_reply(variant: int, position: Sequence[float], current: Sequence[float] | None = None,
                 velocity: Sequence[float] | None = None, touch: Sequence[int] | None = None, status: int = 0,
                 mode: str = "position") -> bytes:
    """A stuffed reply frame as the hand would send it (for a simulated hand on a serial port and for
    tests): the inverse of parse_reply up to the int16 truncation. Header: the mode of the command
    answered | the variant."""
    if variant not in REPLY_LENGTHS:
        raise ProtocolError(f"Ability Hand reply variant {variant}: choose 0, 1 or 2")
    pos = _int16(np.asarray(position, float), POSITION_UNITS_PER_DEG, INT16_LIMIT)
    vel_units = VELOCITY_UNITS_PER_DEG_S * 4.0
    zeros = np.zeros(N_MOTORS)
    second = (_int16(np.asarray(velocity if velocity is not None else zeros, float), vel_units, INT16_LIMIT)
              if variant == 1 else _int16(np.asarray(current if current is not None else zeros, float),
                                          CURRENT_UNITS_PER_A, None))
    body = bytearray([MODES[mode] | variant])
    for p, s in zip(pos, second):
        body += struct.pack("<hh", p, s)
    if variant == 2:
        body += struct.pack("<6h", *_int16(np.asarray(velocity if velocity is not None else zeros, float),
                                           vel_units, INT16_LIMIT))
    else:
        t = np.zeros(N_TOUCH, np.int64) if touch is None else np.asarray(touch, np.int64)
        if t.shape != (N_TOUCH,) or t.min() < 0 or t.max() > 0xFFF:
            raise ProtocolError(f"touch must be {N_TOUCH} values in 0..4095")
        for k in range(N_TOUCH // 2):
            a, b = int(t[2 * k]), int(t[2 * k + 1])
            body += bytes([a & 0xFF, (a >> 8) | ((b & 0x0F) << 4), b >> 4])
    body.append(status & 0xFF)
    return stuff(bytes(body) + bytes([checksum(bytes(body))]))
