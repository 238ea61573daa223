"""MAVLink 2 frames as bytes (mavwire/frames.py), held to pymavlink: the same checksum, the same
frames, the same frame boundaries in a stream, and no corrupted frame taken as intact."""
from __future__ import annotations

import os

from hypothesis import given, settings
from hypothesis import strategies as st

from mavwire import frames

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402


@given(st.binary(max_size=300), st.integers(0, 300))
def test_crc16_is_pymavlinks_x25_checksum_and_continues_across_pieces(data, cut):
    assert frames.crc16(data) == mavlink2.x25crc(data).crc
    assert frames.crc16(data[cut:], frames.crc16(data[:cut])) == mavlink2.x25crc(data).crc


_float = st.floats(width=32, allow_nan=False)
_items = st.tuples(st.integers(0, 255), st.integers(0, 255), st.integers(0, 65535), st.integers(0, 255),
                   st.integers(0, 65535), st.integers(0, 1), st.integers(0, 1), _float, _float, _float, _float,
                   st.integers(-2**31, 2**31 - 1), st.integers(-2**31, 2**31 - 1), _float, st.integers(0, 2))


@given(_items, st.integers(0, 255), st.integers(0, 255), st.integers(1, 255), st.integers(0, 255))
def test_a_frame_template_frames_as_pymavlink_packs_at_every_sequence(fields, seq, other_seq, system, component):
    msg = mavlink2.MAVLink_mission_item_int_message(*fields)
    payload = msg.unpacker.pack(*[getattr(msg, name) for name in msg.ordered_fieldnames])
    template = frames.FrameTemplate(msg.id, msg.crc_extra, payload, system=system, component=component)
    for packet_seq in (seq, other_seq, seq):  # reusable: nothing consumed, any order
        mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
        mav.seq = packet_seq
        assert template.frame(packet_seq) == msg.pack(mav)


def _stream_piece(draw_kind: str, mav, junk: bytes) -> bytes:
    if draw_kind == "junk":
        return junk
    if draw_kind == "v1":
        return bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav, force_mavlink1=True))
    if draw_kind == "signed":
        mav.signing.secret_key, mav.signing.sign_outgoing = b"k" * 32, True
        try:
            return bytes(mav.mission_request_int_encode(255, 190, 3, 0).pack(mav))
        finally:
            mav.signing.sign_outgoing = False
    return bytes(mav.statustext_encode(6, draw_kind.encode() * 5).pack(mav))


@settings(max_examples=200)
@given(st.lists(st.tuples(st.sampled_from(["junk", "v1", "signed", "v2"]),
                          st.binary(min_size=1, max_size=12).filter(lambda b: b[0] not in (0xFD, 0xFE))),
                max_size=12),
       st.integers(0, 400), st.data())
def test_cutting_a_stream_at_frame_boundaries_leaves_pymavlinks_parse_unchanged(pieces, cut, data):
    # Any byte stream (frames, junk, a frame broken in two), cut with frame_length and handed to a
    # parser piece by piece, gives the messages the whole stream gives, and the parser holds
    # nothing between pieces: so the link can take some frames out of a stream on the way.
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    stream = b"".join(_stream_piece(kind, mav, junk) for kind, junk in pieces)
    if stream and data.draw(st.booleans()):
        broken = cut % len(stream)
        stream = stream[:broken] + bytes((stream[broken] ^ 0x5A,)) + stream[broken + 1:]

    def parsed(chunks):
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        out = []
        for chunk in chunks:
            out += [(m.get_type(), bytes(m.get_msgbuf())) for m in parser.parse_buffer(chunk) or ()]
            assert chunk is chunks[-1] or parser.buf_len() == 0
        return out

    chunks, at = [], 0
    while at < len(stream):
        length = frames.frame_length(stream, at)
        if length is None:
            break
        chunks.append(stream[at:at + length])
        at += length
    assert parsed(chunks) == parsed([stream[:at]])
    if at < len(stream):  # an incomplete frame at the end: it is what pymavlink still waits for
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        parser.parse_buffer(stream[:at])
        parser.parse_buffer(stream[at:])
        assert parser.buf_len() == len(stream) - at


def _request_frame(seq: int = 7) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(mav.mission_request_encode(255, 190, seq, 0).pack(mav))


def test_frame_is_intact_only_as_sent():
    frame = _request_frame()
    extra = mavlink2.MAVLink_mission_request_message.crc_extra
    assert frames.frame_is_intact(frame, extra)
    assert not frames.frame_is_intact(frame, mavlink2.MAVLink_mission_request_int_message.crc_extra)
    for at in range(1, len(frame)):  # CRC-16 catches every single-bit error
        for bit in range(8):
            broken = frame[:at] + bytes((frame[at] ^ 1 << bit,)) + frame[at + 1:]
            if frames.frame_length(broken, 0) == len(broken):
                assert not frames.frame_is_intact(broken, extra), (at, bit)


def test_frame_length_waits_for_the_whole_frame():
    frame = _request_frame()
    assert frames.frame_length(frame, 0) == len(frame)
    assert all(frames.frame_length(frame[:end], 0) is None for end in range(1, len(frame)))
    assert frames.frame_length(b"ab" + frame, 0) == 2  # junk up to the next marker
    assert frames.frame_length(b"abc", 0) == 3
