"""Builds the flight's :class:`~groundstation.app.status.FlightStatus` snapshot each tick and hands it to the display.

The flight loop calls :meth:`StatusPublisher.before_takeoff` or :meth:`StatusPublisher.tick`
once per control tick; the publisher keeps what a snapshot needs across ticks (running leg
figures, the link's health, the last STATUSTEXT lines) so the loop itself does not.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

from groundstation.app.status import FlightStatus, LinkHealth
from groundstation.link.telemetry import MessageRates, TickSample
from groundstation.method.frames import tilt_from_quat

LINK_STATUS_EVERY_TICKS = 10
"""The link part of the snapshot is rebuilt every this many ticks (5 Hz at 50 Hz)."""
WARN_TRACKING_FRACTION = 0.75
"""A tracking error above this fraction of the limit is shown as a warning."""
STATUSTEXT_LINES = 5
"""How many of the vehicle's most recent STATUSTEXT lines a snapshot carries."""
LEGS = ("outbound", "return")


def _v3(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


class RunningLegs:
    """Running RMSE and maximum of the position error per leg, m (the live figures; report.json
    recomputes them from flight.csv)."""

    def __init__(self):
        self._n = {leg: 0 for leg in LEGS}
        self._sum_sq = {leg: 0.0 for leg in LEGS}
        self._max = {leg: 0.0 for leg in LEGS}

    def add(self, leg: str, error_m: float) -> None:
        if leg not in self._n:
            return
        self._n[leg] += 1
        self._sum_sq[leg] += error_m * error_m
        self._max[leg] = max(self._max[leg], error_m)

    def rmse_m(self) -> dict[str, float]:
        return {k: math.sqrt(self._sum_sq[k] / n) for k, n in self._n.items() if n}

    def max_error_m(self) -> dict[str, float]:
        return {k: self._max[k] for k, n in self._n.items() if n}


class StatusPublisher:
    """One snapshot a tick for ``display`` (``dashboard.Display``: ``update(status)``)."""

    def __init__(self, mission, session, telemetry, profile, run_dir, display):
        self.mission = mission
        self.session = session
        self.telemetry = telemetry
        self.profile = profile
        self.run_dir = str(run_dir)
        self.display = display
        self.legs = RunningLegs()
        self.status: FlightStatus | None = None
        self.phase_times_s: dict = {}
        self.mission_duration_s = 0.0
        self.response: tuple[str, ...] | None = None  # set by the flight when it identifies the vehicle's lag
        self._rates = MessageRates(session)
        self._link_health = LinkHealth()
        self._statustexts: tuple[str, ...] = ()
        self._statustext_seen = -1
        self._ticks = 0
        self._ground_d_m: float | None = None  # down of the first position, on the ground before take-off
        self._abort: tuple[float, float | None] | None = None  # (t_s, height_m) at the abort landing's start

    def _height_m(self, pos_ned_m) -> float | None:
        if pos_ned_m is None:
            return None
        if self._ground_d_m is None:
            self._ground_d_m = float(pos_ned_m[2])
        return self._ground_d_m - float(pos_ned_m[2])

    def _link_now(self, rates_hz: dict[str, float], disarmed: bool = False) -> LinkHealth:
        """The link's health from the session as it is now (``disarmed``: the flight saw the
        disarm acknowledged, which the next HEARTBEAT will say too)."""
        session = self.session
        stats = session.connection.stats
        hb = session.vehicle
        return LinkHealth(
            connected=True, heartbeat_age_s=session.heartbeat_age_s(), msg_rates_hz=rates_hz,
            packets_received=stats.packets_received, packets_lost=stats.packets_lost,
            armed=hb.armed and not disarmed, mode=self.profile.mode_name(hb.custom_mode))

    def _link(self, now_s: float) -> LinkHealth:
        self._ticks += 1
        if self._ticks % LINK_STATUS_EVERY_TICKS == 1 or not self._link_health.connected:
            self._link_health = self._link_now(dict(self._rates.update(now_s)))
            tel = self.telemetry
            if tel.statustext_count != self._statustext_seen:
                self._statustext_seen = tel.statustext_count
                self._statustexts = tuple(text for _, text in list(tel.statustexts)[-STATUSTEXT_LINES:])
        return self._link_health

    def before_takeoff(self, s: TickSample, warnings: Sequence[str]) -> None:
        """A snapshot while connecting, streaming, entering offboard and arming."""
        self.status = FlightStatus(
            mission=self.mission.name, return_mode=self.mission.return_leg.mode, phase="connect", t_s=0.0,
            pos_ned_m=s.pos_ned_m, height_m=self._height_m(s.pos_ned_m), link=self._link(s.time_ms / 1000.0),
            warnings=tuple(warnings),
            statustexts=self._statustexts, max_tracking_error_m=self.mission.safety.max_tracking_error_m,
            run_dir=self.run_dir)
        self.display.update(self.status)

    def tick(self, s: TickSample, t_s: float, ref_ned_m, phase: str, error_m: float, fd_est_ned_n, fd_ff_ned_n,
             thrust_n: float, thrust_norm: float | None, map_samples: int, warnings: Sequence[str],
             abort_reason: str | None, flying: bool, aborting: bool) -> None:
        """A snapshot in flight. ``flying``: the mission's reference is being flown (legs count,
        tracking warnings shown); ``aborting``: the abort landing."""
        warnings = list(warnings)
        limit = self.mission.safety.max_tracking_error_m
        if error_m > WARN_TRACKING_FRACTION * limit and flying:
            warnings.append(f"tracking error {error_m:.2f} m (limit {limit:g} m)")
        height_m = self._height_m(s.pos_ned_m)
        if aborting and self._abort is None:
            self._abort = (t_s, height_m)
        self.status = FlightStatus(
            mission=self.mission.name, return_mode=self.mission.return_leg.mode,
            phase="aborted" if aborting else phase, t_s=t_s,
            mission_duration_s=self.mission_duration_s, phase_times_s=self.phase_times_s,
            pos_ned_m=s.pos_ned_m, ref_ned_m=ref_ned_m, error_m=error_m, leg_rmse_m=self.legs.rmse_m(),
            leg_max_error_m=self.legs.max_error_m(), fd_est_ned_n=_v3(fd_est_ned_n),
            fd_ff_ned_n=None if fd_ff_ned_n is None else _v3(fd_ff_ned_n),
            fd_true_ned_n=s.true_fd_ned_n, thrust_n=thrust_n, thrust_norm=thrust_norm,
            tilt_deg=math.degrees(tilt_from_quat(s.q_wxyz)), map_samples=map_samples,
            link=self._link(s.time_ms / 1000.0), warnings=tuple(warnings), statustexts=self._statustexts,
            abort_reason=abort_reason, max_tracking_error_m=limit, run_dir=self.run_dir, height_m=height_m,
            abort_t_s=self._abort[0] if self._abort else None, abort_height_m=self._abort[1] if self._abort else None,
            response=self.response)
        self.display.update(self.status)

    def final(self, aborted: bool, abort_reason: str | None, warnings: Sequence[str],
              disarmed: bool = False) -> FlightStatus:
        """The last snapshot, for the display's closing frame and summary: the link as the
        session knows it now (``disarmed``: the flight ended with the disarm acknowledged, so the
        frame does not show the vehicle armed because no HEARTBEAT has said so yet)."""
        base = self.status or FlightStatus(mission=self.mission.name, return_mode=self.mission.return_leg.mode)
        link = self._link_now(base.link.msg_rates_hz, disarmed) if self.status is not None else base.link
        return replace(base, phase="aborted" if aborted else "done", abort_reason=abort_reason,
                       leg_rmse_m=self.legs.rmse_m(), leg_max_error_m=self.legs.max_error_m(),
                       warnings=tuple(warnings), link=link)
