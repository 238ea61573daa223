"""The pymavlink backend's event stream (habc_mission/link/client.py)."""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission.link.client import PymavlinkClient


class LinkThatDeliversAtOnce:
    """A link whose receive thread hands a message to a new subscription before subscribe returns
    (the race a real receive thread can win)."""

    def __init__(self):
        self.subscribed, self.unsubscribed = [], []

    def subscribe(self, types, callback, **_):
        callback(mavlink2.MAVLink_mission_current_message(seq=3))
        self.subscribed.append(callback)
        return "subscription"

    def unsubscribe(self, subscription):
        self.unsubscribed.append(subscription)


def test_an_event_arriving_while_the_stream_subscribes_is_kept():
    link = LinkThatDeliversAtOnce()
    stream = PymavlinkClient(link).open_events()
    assert stream.get(timeout=0).seq == 3  # main: NameError on `stream` in the receive thread's callback
    stream.close()
    assert link.unsubscribed == ["subscription"]
