"""MAVLink 2 message signing on the vehicle side (mavlink.io/en/guide/message_signing.html).

With a key, every link of the emulator signs what it sends and accepts only messages whose
signature is right and whose timestamp is newer than the last one seen on that stream
(link id, system, component): pymavlink's ``MAVLink.signing`` does the checks, this module sets
it up per link and decides what may come unsigned. As ArduPilot (GCS_Signing.cpp), only
RADIO_STATUS and RADIO (from radios that cannot sign) are accepted unsigned; everything else
unsigned or wrongly signed, HEARTBEAT included, is dropped and counted.

The key is 32 bytes; ``key_from_passphrase`` derives it as MAVProxy's ``signing setup`` does
(SHA-256 of the passphrase), ``key_from_file`` reads the passphrase from a file's first line
(both from mavwire, the link derives its key with the same functions).
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavwire.signing import KEY_BYTES, key_from_file, key_from_passphrase

__all__ = ["SigningStats", "UNSIGNED_ALLOWED", "VehicleSigning", "key_from_file", "key_from_passphrase",
           "signing_timestamp"]

UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_RADIO})
EPOCH_2015_S = 1420070400  # signing timestamps count 10 us units from 2015-01-01


def signing_timestamp(unix_s: float | None = None) -> int:
    """Now as a MAVLink 2 signing timestamp (10 us units since 2015-01-01)."""
    unix_s = time.time() if unix_s is None else unix_s
    return int(max(unix_s - EPOCH_2015_S, 0) * 100_000)


@dataclass
class SigningStats:
    """Per emulator: what the links' parsers counted (see ``VehicleSigning.stats``)."""

    good: int = 0
    bad_signature: int = 0   # signed, but wrong key, tampered or replayed
    unsigned_accepted: int = 0
    rejected: int = 0        # dropped: unsigned or badly signed, and not allowed unsigned
    rejected_ids: dict[int, int] = field(default_factory=dict)


class VehicleSigning:
    """Signing for every link of one emulator (``attach(link)`` from the transport's hook)."""

    def __init__(self, key: bytes, *, unsigned_allowed: frozenset[int] = UNSIGNED_ALLOWED) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(key)}")
        self.key = key
        self.unsigned_allowed = unsigned_allowed
        self._links: list = []
        self.rejected_ids: dict[int, int] = {}
        # One table of (link id, system, component) -> last timestamp for all links, so that a
        # packet captured on one connection cannot be replayed on another.
        self.streams: dict[tuple[int, int, int], int] = {}

    def attach(self, link) -> None:
        signing = link.mav.signing
        signing.secret_key = self.key
        signing.sign_outgoing = True
        signing.link_id = len(self._links) % 256
        signing.timestamp = signing_timestamp()
        signing.allow_unsigned_callback = self._allow_unsigned
        signing.stream_timestamps = self.streams
        mav = link.mav
        mav.check_signature = lambda buf, sys_id, comp_id: self._check(mav, buf, sys_id, comp_id)
        self._links.append(link)

    def _check(self, mav, msgbuf, src_system: int, src_component: int) -> bool:
        """The spec's checks, in an order where a forged packet changes nothing: signature first,
        then the timestamp (newer than the stream's last, or for a new stream at most one minute
        behind ours); only a packet passing both moves the stream's timestamp on."""
        signing = mav.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        link_id = msgbuf[-13]
        low, high = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = low + (high << 32)
        key = (link_id, src_system, src_component)
        last = self.streams.get(key)
        if last is not None and timestamp <= last:
            return False  # a replay, or an old packet
        if last is None and timestamp + 6_000_000 < signing.timestamp:
            return False  # a new stream more than a minute in the past
        self.streams[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        if msg_id in self.unsigned_allowed:
            return True
        self.rejected_ids[msg_id] = self.rejected_ids.get(msg_id, 0) + 1
        return False

    @property
    def stats(self) -> SigningStats:
        s = SigningStats(rejected_ids=dict(self.rejected_ids))
        for link in self._links:
            sig = link.mav.signing
            s.good += sig.goodsig_count
            s.bad_signature += sig.badsig_count
            s.unsigned_accepted += sig.unsigned_count
            s.rejected += sig.reject_count
        return s
