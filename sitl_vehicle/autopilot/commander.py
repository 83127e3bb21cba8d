"""Flight modes, arming, offboard proof of life and the offboard-loss failsafe (PX4 commander rules).

Pure state machine: every method takes the simulated time; nothing here reads a clock.

PX4 custom mode: custom_mode = (main << 16) | (sub << 24). Supported: OFFBOARD (main 6),
AUTO.LOITER (4, 3), AUTO.LAND (4, 6). Boots disarmed in AUTO.LOITER.

Rules (docs/autopilot.md "Commander"):
- OFFBOARD is accepted only while the offboard signal is alive: the newest setpoint is younger
  than COM_OF_LOSS_T and at least OFFBOARD_MIN_SETPOINTS arrived without a gap longer than that.
- Arming is accepted when landed and in an armable mode (AUTO.LOITER, or OFFBOARD with a live
  signal); refused in the air and in AUTO.LAND unless forced. Disarming is accepted when landed,
  refused in the air unless forced.
- OFFBOARD, armed and no setpoint for COM_OF_LOSS_T: failsafe -> AUTO.LAND (the land behaviour
  itself is autopilot/position_hold.py), announced by STATUSTEXT.
- AUTO.LAND and landed: disarm (announced), failsafe cleared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# PX4 main modes
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
# PX4 AUTO sub modes
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6

# MAVLink MAV_SEVERITY
SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_INFO = 6

COM_OF_LOSS_T_DEFAULT_S = 0.5
"""Offboard loss timeout, s (DESIGN; PX4's own default is 1.0 s)."""
COM_OF_LOSS_T_MAX_S = 60.0
"""PX4's upper bound of COM_OF_LOSS_T, s."""
OFFBOARD_MIN_SETPOINTS = 5
"""Setpoints that must have streamed (no gap > COM_OF_LOSS_T) before OFFBOARD is accepted:
0.1 s of the ground station's 50 Hz stream, enough to show it is a stream and not one message."""

_MODE_NAMES = {
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_AUTO, SUB_AUTO_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_AUTO_LAND): "AUTO.LAND",
}


def mode_name(main_mode: int, sub_mode: int = 0) -> str:
    """Human-readable PX4 mode name, e.g. 'AUTO.LAND', or 'main 2 sub 0' if unsupported."""
    key = (main_mode, 0) if main_mode != MAIN_AUTO else (main_mode, sub_mode)
    return _MODE_NAMES.get(key, f"main {main_mode} sub {sub_mode}")


def encode_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 custom_mode = (main << 16) | (sub << 24)."""
    return (int(main_mode) << 16) | (int(sub_mode) << 24)


@dataclass(frozen=True)
class CommandOutcome:
    """Result of a command: accepted or not, and why (the text a STATUSTEXT / log would show)."""

    accepted: bool
    reason: str


class Commander:
    """Mode and arming state machine.

    Parameters
    ----------
    com_of_loss_t_s : COM_OF_LOSS_T, s (offboard loss timeout, simulated time).
    """

    def __init__(self, com_of_loss_t_s: float = COM_OF_LOSS_T_DEFAULT_S) -> None:
        self.com_of_loss_t_s = float(com_of_loss_t_s)
        self.armed = False
        self.main_mode = MAIN_AUTO
        self.sub_mode = SUB_AUTO_LOITER
        self.failsafe = False
        self.mode_epoch = 0
        """Incremented at every mode change or arming (the position hold captures its target then)."""
        self._last_setpoint_t_s: float | None = None
        self._setpoint_streak = 0
        self._texts: list[tuple[int, str]] = []

    # -- state -------------------------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return encode_custom_mode(self.main_mode, self.sub_mode)

    @property
    def mode(self) -> str:
        return mode_name(self.main_mode, self.sub_mode)

    @property
    def is_offboard(self) -> bool:
        return self.main_mode == MAIN_OFFBOARD

    @property
    def is_land(self) -> bool:
        return self.main_mode == MAIN_AUTO and self.sub_mode == SUB_AUTO_LAND

    @property
    def is_loiter(self) -> bool:
        return self.main_mode == MAIN_AUTO and self.sub_mode == SUB_AUTO_LOITER

    def setpoint_age_s(self, t_s: float) -> float:
        """Time since the newest setpoint, s (inf if none ever)."""
        if self._last_setpoint_t_s is None:
            return math.inf
        return t_s - self._last_setpoint_t_s

    def offboard_signal_ok(self, t_s: float) -> bool:
        """Proof of life: newest setpoint younger than COM_OF_LOSS_T, and a stream of them."""
        return (self.setpoint_age_s(t_s) <= self.com_of_loss_t_s
                and self._setpoint_streak >= OFFBOARD_MIN_SETPOINTS)

    def pop_status_texts(self) -> list[tuple[int, str]]:
        """(MAV_SEVERITY, text) announcements since the last call, oldest first."""
        texts, self._texts = self._texts, []
        return texts

    def announce(self, severity: int, text: str) -> None:
        self._texts.append((severity, text))

    # -- inputs -------------------------------------------------------------------------------
    def on_setpoint(self, t_s: float) -> None:
        """A valid offboard setpoint arrived at simulated time t_s."""
        if self.setpoint_age_s(t_s) > self.com_of_loss_t_s:
            self._setpoint_streak = 1
        else:
            self._setpoint_streak += 1
        self._last_setpoint_t_s = t_s

    def set_mode(self, t_s: float, main_mode: int, sub_mode: int = 0) -> CommandOutcome:
        """Request a mode; OFFBOARD needs a live offboard signal."""
        name = mode_name(main_mode, sub_mode)
        if main_mode == MAIN_OFFBOARD:
            if not self.offboard_signal_ok(t_s):
                reason = (f"OFFBOARD refused: no offboard signal (need {OFFBOARD_MIN_SETPOINTS} setpoints, "
                          f"newest younger than COM_OF_LOSS_T {self.com_of_loss_t_s:g} s)")
                self.announce(SEVERITY_WARNING, reason)
                return CommandOutcome(False, reason)
            sub_mode = 0
        elif not (main_mode == MAIN_AUTO and sub_mode in (SUB_AUTO_LOITER, SUB_AUTO_LAND)):
            reason = f"mode {name} not supported (OFFBOARD, AUTO.LOITER, AUTO.LAND are)"
            return CommandOutcome(False, reason)
        if (main_mode, sub_mode) != (self.main_mode, self.sub_mode):
            self._switch(main_mode, sub_mode)
        self.failsafe = False   # an accepted mode request is a takeover from the failsafe
        return CommandOutcome(True, f"mode {name}")

    def land(self, t_s: float) -> CommandOutcome:
        """MAV_CMD_NAV_LAND: switch to AUTO.LAND (hold horizontal position, descend, disarm)."""
        out = self.set_mode(t_s, MAIN_AUTO, SUB_AUTO_LAND)
        if out.accepted:
            self.announce(SEVERITY_INFO, "Landing")
        return out

    def arm(self, t_s: float, arm: bool, landed: bool, force: bool = False) -> CommandOutcome:
        """Arm or disarm; ``landed`` comes from the land detector."""
        if arm:
            if self.armed:
                return CommandOutcome(True, "already armed")
            if not force:
                if not landed:
                    return self._deny("Arming denied: vehicle in air")
                if self.is_land:
                    return self._deny("Arming denied: not in an armable mode (AUTO.LAND)")
                if self.is_offboard and not self.offboard_signal_ok(t_s):
                    return self._deny("Arming denied: no offboard signal")
            self.armed = True
            self.failsafe = False
            self.mode_epoch += 1
            self.announce(SEVERITY_INFO, "Armed" + (" (forced)" if force else ""))
            return CommandOutcome(True, "armed")
        if not self.armed:
            return CommandOutcome(True, "already disarmed")
        if not landed and not force:
            return self._deny("Disarming denied: vehicle in air (force to disarm)")
        self._disarm("Disarmed" + (" (forced)" if force else ""))
        return CommandOutcome(True, "disarmed")

    def update(self, t_s: float, landed: bool) -> None:
        """Once per control step: offboard-loss failsafe and auto-disarm after landing."""
        if not self.armed:
            return
        if self.main_mode == MAIN_OFFBOARD:
            last = self._last_setpoint_t_s
            if last is None or t_s - last > self.com_of_loss_t_s:
                self._switch(MAIN_AUTO, SUB_AUTO_LAND)
                self.failsafe = True
                self.announce(SEVERITY_CRITICAL, "Failsafe: offboard signal lost, landing")
        if landed and self.main_mode == MAIN_AUTO and self.sub_mode == SUB_AUTO_LAND:
            self._disarm("Landing detected, disarmed")
            self.failsafe = False

    # -- internals ----------------------------------------------------------------------------
    def _switch(self, main_mode: int, sub_mode: int) -> None:
        self.main_mode, self.sub_mode = main_mode, sub_mode
        self.mode_epoch += 1

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.mode_epoch += 1
        self.announce(SEVERITY_INFO, text)

    def _deny(self, reason: str) -> CommandOutcome:
        self.announce(SEVERITY_WARNING, reason)
        return CommandOutcome(False, reason)
