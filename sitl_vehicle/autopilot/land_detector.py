"""Land detector: landed / in air from ground contact, thrust and velocity (after PX4's MC land detector).

PX4 (MulticopterLandDetector) passes through ground contact -> maybe landed -> landed, each stage
requiring low thrust and small velocity for part of LNDMC_TRIG_TIME (1 s). The simulated vehicle
knows its ground contact from the physics, so one stage is enough:

- landed -> in air: as soon as the physics reports no ground contact.
- in air -> landed: ground contact AND collective thrust below LOW_THRUST_FRAC of hover AND speed
  below MAX_SPEED_M_S, all held for TRIGGER_TIME_S.
"""

from __future__ import annotations

from collections.abc import Sequence

LOW_THRUST_FRAC = 0.3
"""Collective thrust / hover thrust below which the motors cannot be carrying the vehicle (PX4's
low-thrust test uses 0.3 of the range between minimum and hover thrust)."""
MAX_SPEED_M_S = 0.25
"""Estimated speed below which the vehicle is at rest, m/s (PX4 LNDMC_Z_VEL_MAX is 0.25 m/s)."""
TRIGGER_TIME_S = 0.3
"""How long the landed conditions must hold, s (about PX4's maybe-landed stage of 1/3 LNDMC_TRIG_TIME)."""


class LandDetector:
    """Hysteretic landed flag. Boots landed (the vehicle starts on the ground)."""

    def __init__(self, hover_thrust_n: float) -> None:
        self._low_thrust_n = LOW_THRUST_FRAC * hover_thrust_n
        self.landed = True
        self._since_s: float | None = None

    def update(self, t_s: float, on_ground: bool, collective_n: float, vel_ned_m_s: Sequence[float]) -> bool:
        """Feed one step (ground contact, collective thrust N, estimated velocity NED m/s);
        returns the landed flag."""
        if not on_ground:
            self.landed = False
            self._since_s = None
            return False
        if self.landed:
            return True
        vn, ve, vd = vel_ned_m_s
        if collective_n < self._low_thrust_n and vn * vn + ve * ve + vd * vd < MAX_SPEED_M_S ** 2:
            if self._since_s is None:
                self._since_s = t_s
            elif t_s - self._since_s >= TRIGGER_TIME_S - 1e-9:
                self.landed = True
        else:
            self._since_s = None
        return self.landed
