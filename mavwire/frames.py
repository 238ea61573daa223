"""MAVLink 2 frames as bytes (mavlink.io/en/guide/serialization.html), for a hot path where building
a pymavlink message object per frame costs more than the exchange itself (a 500-item upload).

    frame_length(data, start) -> int | None    bytes of the frame at ``start`` (None: not all there)
    crc16(data, crc=CRC_INIT) -> int           CRC-16/MCRF4XX, the X.25 checksum MAVLink uses
    frame_is_intact(frame, crc_extra) -> bool  its checksum (with the message's CRC_EXTRA) matches
    FrameTemplate(msg_id, crc_extra, payload, system=, component=)   a frame but for its sequence
    FrameTemplate.frame(seq)                   ... the unsigned MAVLink 2 frame with that sequence

Frame boundaries follow pymavlink's parser exactly (mavlink.io "Packet Format"; pymavlink
``MAVLink.__parse_char_legacy``): a v2 frame is 0xFD, payload length, incompat flags, compat flags,
sequence, system, component, 3-byte message id, payload, 2-byte checksum, and 13 signature bytes
when incompat flag 0x01 is set; a v1 frame is 0xFE with a 6-byte header; any other byte is junk up
to the next marker. So a stream can be cut into frames here and each piece handed to pymavlink
without moving its frame boundaries. Signed frames are not made or checked here.
"""
from __future__ import annotations

import binascii

V2_MARKER = 0xFD
V1_MARKER = 0xFE
V2_HEADER_BYTES = 10
V1_HEADER_BYTES = 6
CRC_BYTES = 2
SIGNATURE_BYTES = 13
IFLAG_SIGNED = 0x01
CRC_INIT = 0xFFFF
MAX_PAYLOAD_BYTES = 255

# binascii.crc_hqx is CRC-16 with polynomial 0x1021 fed most significant bit first; MAVLink's
# MCRF4XX is the same polynomial fed least significant bit first. Feeding crc_hqx bit-reversed
# bytes and bit-reversing its register turns one into the other, at C speed (pymavlink's own
# checksum is a Python loop per byte unless the optional fastcrc is installed).
_REVERSED_BITS = bytes(int(f"{value:08b}"[::-1], 2) for value in range(256))


def _reverse16(value: int) -> int:
    return _REVERSED_BITS[value & 0xFF] << 8 | _REVERSED_BITS[value >> 8]


def crc16(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/MCRF4XX of ``data`` continuing from ``crc`` (MAVLink's frame checksum)."""
    return _reverse16(binascii.crc_hqx(data.translate(_REVERSED_BITS), _reverse16(crc)))


def frame_length(data: bytes, start: int) -> int | None:
    """Length of the frame beginning at ``data[start]`` as pymavlink's parser delimits it: a whole
    v1 or v2 frame, or the junk bytes up to the next marker; None if the frame is not complete yet."""
    marker = data[start]
    if marker == V2_MARKER or marker == V1_MARKER:
        if len(data) - start < 3:
            return None
        if marker == V2_MARKER:
            length = V2_HEADER_BYTES + data[start + 1] + CRC_BYTES
            if data[start + 2] & IFLAG_SIGNED:
                length += SIGNATURE_BYTES
        else:
            length = V1_HEADER_BYTES + data[start + 1] + CRC_BYTES
        return length if len(data) - start >= length else None
    v2, v1 = data.find(b"\xfd", start + 1), data.find(b"\xfe", start + 1)
    ends = [at for at in (v2, v1) if at >= 0]
    return (min(ends) if ends else len(data)) - start


def frame_is_intact(frame: bytes, crc_extra: int) -> bool:
    """True if an unsigned v2 ``frame`` (one whole frame) carries the checksum of its header and
    payload followed by the message's ``crc_extra`` (which also tells a different message layout)."""
    end = len(frame) - CRC_BYTES
    crc = crc16(frame[1:end] + bytes((crc_extra,)))
    return crc == frame[end] | frame[end + 1] << 8


def strip_payload(payload: bytes) -> bytes:
    """The payload as MAVLink 2 sends it: trailing zero bytes dropped, at least one byte kept."""
    stripped = payload.rstrip(b"\x00")
    return stripped if stripped else payload[:1]


class FrameTemplate:
    """An unsigned MAVLink 2 frame of one payload from one sender, whole but for its packet
    sequence: made once, then each frame of it costs the checksum's last steps and a concatenation."""

    __slots__ = ("_head", "_tail", "_register_after_head", "_reversed_tail")

    def __init__(self, msg_id: int, crc_extra: int, payload: bytes, *, system: int, component: int):
        payload = strip_payload(payload)
        if len(payload) > MAX_PAYLOAD_BYTES:
            raise ValueError(f"message {msg_id}: payload of {len(payload)} bytes, MAVLink 2 holds at most 255")
        self._head = bytes((V2_MARKER, len(payload), 0, 0))  # marker, length, incompat, compat flags
        self._tail = bytes((system, component, msg_id & 0xFF, msg_id >> 8 & 0xFF, msg_id >> 16)) + payload
        # crc16() taken apart around the sequence byte, in crc_hqx's bit-reversed terms (CRC_INIT
        # reads the same reversed): the register after the head, and the tail with CRC_EXTRA.
        self._register_after_head = binascii.crc_hqx(self._head[1:].translate(_REVERSED_BITS), CRC_INIT)
        self._reversed_tail = (self._tail + bytes((crc_extra,))).translate(_REVERSED_BITS)

    def frame(self, seq: int) -> bytes:
        """The frame with packet sequence ``seq`` (0-255)."""
        register = binascii.crc_hqx(_REVERSED_BITS[seq:seq + 1], self._register_after_head)
        crc = _reverse16(binascii.crc_hqx(self._reversed_tail, register))
        return self._head + bytes((seq,)) + self._tail + bytes((crc & 0xFF, crc >> 8))
