"""Test helper: bring an in-process Simulator into armed OFFBOARD the way a ground station does."""

from __future__ import annotations

from sitl_vehicle.simulator import Simulator

LEVEL_Q_WXYZ = (1.0, 0.0, 0.0, 0.0)
PX4_OFFBOARD_MAIN_MODE = 6
STEPS_PER_SETPOINT = 10  # 50 Hz setpoints at the 500 Hz step


def arm_in_offboard(sim: Simulator, setpoints: int = 6) -> None:
    """Stream ``setpoints`` zero-thrust level setpoints at 50 Hz (PX4's proof of life), then
    switch to OFFBOARD and arm; fails the test if either is refused."""
    for _ in range(setpoints):
        sim.set_attitude_target(LEVEL_Q_WXYZ, 0.0)
        for _ in range(STEPS_PER_SETPOINT):
            sim.step()
    mode, arm = sim.set_mode(PX4_OFFBOARD_MAIN_MODE), sim.arm(True)
    assert mode.accepted and arm.accepted, (mode, arm)
