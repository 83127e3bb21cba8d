"""The truth link: what the physics knows and a firmware would not forward, sent to the ground
station on a MAVLink link of its own (a firmware does not relay our DEBUG_VECTs).

Carries, at TRUTH_RATE_HZ of simulated time, stamped with the physics' time in us: DEBUG_VECT
``TRUE_FD`` (the true disturbance force, N, NED, as windback's own vehicle sends it) and
DEBUG_VECT ``TRUE_POS`` (the true position, m, NED: what the firmware's estimate is judged
against). No HEARTBEAT: the link is one-way and its listener merges it with the firmware's own
link, where a second heartbeat of the same system id would be taken for the vehicle's.
``gcs fly --sitl`` with a firmware opens a port for it and passes it as ``sitl --truth-url``
(docs/wire.md "Truth link").
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from sitl_vehicle.firmware.physics import FirmwarePhysics
from sitl_vehicle.wire.link import Link, LinkUrl

TRUTH_RATE_HZ = 50.0
"""Truth samples per second of simulated time: the ground station's control rate."""
#: Component id of the truth link's messages: MAV_COMP_ID_ONBOARD_COMPUTER (191), the id a
#: companion computer on the vehicle would use, so that it is never taken for the autopilot.
TRUTH_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


class TruthLink:
    """Send truth samples (``maybe_send``) at TRUTH_RATE_HZ of simulated time."""

    def __init__(self, url: LinkUrl, system_id: int = 1) -> None:
        self.link = Link("truth", url, system_id=system_id, component_id=TRUTH_COMPONENT_ID)
        self._period_us = int(round(1e6 / TRUTH_RATE_HZ))
        self._next_us = 0
        self.sent = 0

    def maybe_send(self, t_us: int, physics: FirmwarePhysics) -> None:
        """Send the physics' truth if a sample is due at ``t_us`` (called every exchange with the
        firmware: the sample is built only when due)."""
        if t_us < self._next_us:
            return
        self._next_us = t_us - t_us % self._period_us + self._period_us
        truth = physics.truth()
        f = truth.force_ned_n
        self.link.send(mavlink.MAVLink_debug_vect_message(b"TRUE_FD", t_us, f[0], f[1], f[2]))
        p = truth.pos_ned_m
        self.link.send(mavlink.MAVLink_debug_vect_message(b"TRUE_POS", t_us, p[0], p[1], p[2]))
        self.link.flush()
        self.sent += 1

    def close(self) -> None:
        self.link.close()
