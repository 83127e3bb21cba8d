"""ArduPilot's local frame made the world's: its EKF origin set to the physics' home.

ArduPilot's EKF3 takes its origin (the zero of LOCAL_POSITION_NED) from the first good GNSS fix,
wherever the vehicle then stands; fusing motion capture (external navigation) it has none at all
until one is set. The physics spawns the vehicle below the mission's A, so
ArduPilot's local frame would be the world's shifted by the spawn point, and a route given in
the world's frame would fly past the flow it was drawn across (A at the origin, B a route's
length away). PX4 has no such shift here: it fuses the motion-capture pose (external vision),
whose frame is the world's.

The physics reports positions NED from ArduPilot's home (``--home``, the same for both), so an
origin at home makes ArduPilot's local frame the world's. ArduPilot accepts SET_GPS_GLOBAL_ORIGIN
while its EKF has no origin yet (``NavEKF3_core::setOrigin``; refused once set). This module
sends it on one of ArduPilot's MAVLink ports (SITL's SERIAL1, TCP 5762, by default) from boot
until ArduPilot reports GPS_GLOBAL_ORIGIN, and says whether the origin it reports is home.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from sitl_vehicle.wire.geo import EARTH_RADIUS_M, GeoPoint

DEFAULT_ORIGIN_URL = "tcp:127.0.0.1:5762"
"""ArduPilot SITL's SERIAL1 (instance 0): MAVLink 2 by default, free while the ground station
uses SERIAL0 (5760)."""
ARDUPILOT_DEFAULT_HOME = "-35.363261,149.165230,584.0"
"""ArduPilot SITL's home when started without ``--home`` (CMAC, Tools/autotest/locations.txt)."""
SEND_PERIOD_S = 0.5
"""Seconds between two SET_GPS_GLOBAL_ORIGIN (each followed by a request for GPS_GLOBAL_ORIGIN)."""
CONNECT_RETRY_S = 0.5
"""Seconds between two connection attempts: ArduPilot opens its ports only once it boots, and
SITL boots only when a client connects to SERIAL0."""
MATCH_TOLERANCE_M = 0.05
"""How far the reported origin may lie from home and still be home, m (its lat/lon are 1e-7 deg
integers, about 1 cm)."""
MSG_GPS_GLOBAL_ORIGIN = 49


def origin_offset_m(home: GeoPoint, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """North and east distance of (lat, lon) from home, m (flat Earth: metres apart here)."""
    dn = math.radians(lat_deg - home.lat_deg) * EARTH_RADIUS_M
    de = math.radians(lon_deg - home.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    return dn, de


class OriginSetter:
    """A thread that sets ArduPilot's EKF origin to ``home`` over ``url`` (pymavlink's form,
    ``tcp:HOST:PORT``) and reports the outcome with ``log`` once: set at home, or set elsewhere
    (the local frame then is offset from the world's, by how much)."""

    def __init__(self, url: str, home: GeoPoint, log: Callable[[str], None] = print,
                 system_id: int = 245) -> None:
        self.url = url
        self.home = home
        self.log = log
        self.system_id = system_id
        self.result: tuple[float, float] | None = None   # origin offset from home, m, once known
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ardupilot-origin", daemon=True)

    def start(self) -> "OriginSetter":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _connect(self):
        from pymavlink import mavutil
        while not self._stop.is_set():
            try:
                return mavutil.mavlink_connection(self.url, source_system=self.system_id,
                                                  source_component=190, autoreconnect=False)
            except OSError:
                self._stop.wait(CONNECT_RETRY_S)
        return None

    def _run(self) -> None:
        conn = self._connect()
        if conn is None:
            return
        try:
            self._set(conn)
        except OSError as exc:   # ArduPilot went away: the flight is over, or its log says why
            if not self._stop.is_set():
                self.log(f"ardupilot origin: link {self.url} closed before the origin was known ({exc})")
        finally:
            conn.close()

    def _set(self, conn) -> None:
        """Until ArduPilot says its EKF uses GNSS or external navigation (motion capture; its origin
        is then fixed): ask for its origin
        every SEND_PERIOD_S, and set it to home whenever it has none. ArduPilot's EKF3 forgets an
        origin set before it has initialised (``NavEKF3::InitialiseFilter``), so one early set is
        not enough; once set, a second would be refused, so it is sent only while none is known."""
        from pymavlink.dialects.v20 import common as mavlink
        h = self.home
        lat, lon, alt_mm = int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000))
        next_ask = 0.0
        answered = True
        origin: tuple[float, float] | None = None
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_ask:
                target = conn.target_system or 1
                if not answered:   # the last request found no origin: set ours
                    origin = None
                    conn.mav.set_gps_global_origin_send(target, lat, lon, alt_mm, int(time.time() * 1e6))
                conn.mav.command_long_send(target, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           MSG_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0)
                answered = False
                next_ask = now + SEND_PERIOD_S
            msg = conn.recv_match(type=["GPS_GLOBAL_ORIGIN", "STATUSTEXT"], blocking=True, timeout=0.1)
            if msg is None:
                continue
            if msg.get_type() == "GPS_GLOBAL_ORIGIN":
                answered = True
                origin = origin_offset_m(h, msg.latitude * 1e-7, msg.longitude * 1e-7)
                self.result = origin
            elif ("using GPS" in msg.text or "using external nav" in msg.text) and origin is not None:
                self._report(origin)
                return

    def _report(self, origin: tuple[float, float]) -> None:
        dn, de = origin
        h = self.home
        if math.hypot(dn, de) <= MATCH_TOLERANCE_M:
            self.log(f"ardupilot origin: EKF origin at home ({h.lat_deg:.7f}, {h.lon_deg:.7f}): its local "
                     "frame is the world's")
        else:
            self.log(f"ardupilot origin: WARNING: the EKF origin is {dn:+.2f} m north, {de:+.2f} m east of "
                     "home: ArduPilot's local frame is the world's shifted by that, and a route flies that "
                     "far from where the mission drew it")
