"""A frozen snapshot of a flight in progress, published by the flight loop and read by displays.

The flight loop builds one ``FlightStatus`` per control tick (50 Hz) and hands it over by
reference; a display (the live dashboard, the plain progress printer) reads the latest one at
its own pace. Nothing here does I/O: the snapshot is plain data so a display can never slow the
loop or reach into it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]

PHASES = ("takeoff", "outbound", "hold", "return", "land")
"""Flight phases in mission order (DESIGN "What a flight writes")."""


@dataclass(frozen=True)
class LinkHealth:
    """What the MAVLink session knows about the link, at the time of the snapshot."""

    connected: bool = False
    heartbeat_age_s: float | None = None  # wall-clock seconds since the vehicle's last HEARTBEAT
    msg_rates_hz: dict[str, float] = field(default_factory=dict)  # by message type, received
    packets_received: int = 0
    packets_lost: int = 0  # from gaps in the vehicle's MAVLink sequence numbers
    armed: bool = False
    mode: str = ""  # autopilot mode name, e.g. "OFFBOARD"


@dataclass(frozen=True)
class FlightStatus:
    """One control tick of a flight, in vehicle time.

    Positions NED in metres, forces NED in newtons, thrust in newtons, angles in degrees where
    the name says so. ``None`` means "not known yet" (no map recorded, no truth from the vehicle).
    """

    mission: str = ""
    return_mode: str = ""
    phase: str = "connect"  # one of PHASES, or "connect", "done", "aborted"
    t_s: float = 0.0  # vehicle time since the flight's first tick
    mission_duration_s: float = 0.0  # planned total, vehicle time
    phase_times_s: dict[str, tuple[float, float]] = field(default_factory=dict)  # phase -> (start, end)
    pos_ned_m: Vec3 | None = None
    ref_ned_m: Vec3 | None = None
    error_m: float | None = None  # |p - p_ref|
    leg_rmse_m: dict[str, float] = field(default_factory=dict)  # running RMSE per leg so far
    leg_max_error_m: dict[str, float] = field(default_factory=dict)
    fd_est_ned_n: Vec3 | None = None  # live estimate (eq. 7, filtered)
    fd_ff_ned_n: Vec3 | None = None  # recorded force being fed forward (return leg, map mode)
    fd_true_ned_n: Vec3 | None = None  # simulator truth (TRUE_FD), when the vehicle sends it
    thrust_n: float | None = None
    thrust_norm: float | None = None  # 0..1 of the vehicle's maximum total thrust
    tilt_deg: float | None = None
    map_samples: int = 0
    link: LinkHealth = field(default_factory=LinkHealth)
    warnings: tuple[str, ...] = ()  # safety warnings raised by the ground station
    statustexts: tuple[str, ...] = ()  # most recent STATUSTEXT lines from the vehicle, oldest first
    abort_reason: str | None = None
    # Optional extras for displays (added after the fixed fields; None = not given).
    max_tracking_error_m: float | None = None  # safety limit on |p - p_ref|; the dashboard colours the error against it
    run_dir: str | None = None  # where this flight's files are being written
    height_m: float | None = None  # above the ground the vehicle started from, m
    abort_t_s: float | None = None  # vehicle time of the abort (the abort landing's start)
    abort_height_m: float | None = None  # height at the abort, m
    response: tuple[str, ...] | None = None  # the vehicle's response lag and the leads it sets, a line each

    def phase_window(self, phase: str) -> tuple[float, float] | None:
        """Start and end time (s, vehicle time) of ``phase``, or None if not planned."""
        return self.phase_times_s.get(phase)
