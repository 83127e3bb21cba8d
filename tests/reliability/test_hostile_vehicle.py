"""The ground station against a hostile vehicle (issue 13, item 3, the ground station's side): values
no vehicle state can have end the flight with a named reason, frames from other systems change
nothing, and no exception escapes ``flight.fly``. The long run is ``bench/fuzz.py``."""

from __future__ import annotations

import json
import math

from pymavlink.dialects.v20 import all as mavlink2

from hostile_vehicle import MISSION, ROGUE_SYSIDS, VEHICLE_SYSID, _Silent, fuzz_flights  # puts fake_vehicle on the path
from fake_vehicle import FakeVehicle, FakeVehicleTransport

from groundstation.app.exitcodes import EXIT_ABORTED
from groundstation.app.flight import FlyOptions, fly
from groundstation.app.mission import mission_from_dict

BAD_FROM_MS = 7000
"""Vehicle time from which the bad vehicle sends its bad attitude: in the outbound (5.5-10.7 s)."""


class BadAttitudeVehicle(FakeVehicle):
    """The fake vehicle whose ATTITUDE_QUATERNION turns to ``q_bad`` from BAD_FROM_MS on."""

    def __init__(self, q_bad, **kw):
        super().__init__(spawn_ned_m=(0.0, -0.5, 0.0), **kw)
        self.q_bad = q_bad

    def send_bundle(self) -> None:
        if self.t_ms < BAD_FROM_MS:
            return super().send_bundle()
        q, self.q = self.q, self.q_bad
        try:
            super().send_bundle()
        finally:
            self.q = q


def _fly(tmp_path, vehicle, name="run"):
    mission = mission_from_dict(MISSION, "hostile_vehicle.yaml")
    return fly(mission, FlyOptions(transport=FakeVehicleTransport(vehicle), out_dir=tmp_path / name, dashboard=False,
                                   write_plots=False, quiet=True, display=_Silent()))


def test_a_nan_attitude_is_an_abort_with_a_named_reason(tmp_path):
    result = _fly(tmp_path, BadAttitudeVehicle((math.nan, 0.0, 0.0, 0.0)))
    assert result.aborted and result.exit_code == EXIT_ABORTED
    assert result.abort_reason.startswith("vehicle data invalid: ATTITUDE_QUATERNION is not finite"), result.abort_reason
    report = json.loads((result.run_dir / "report.json").read_text())
    assert report["abort_reason"] == result.abort_reason
    assert (result.run_dir / "flight.csv").exists() and (result.run_dir / "map.npz").exists()


def test_a_zero_length_quaternion_is_an_abort_with_a_named_reason(tmp_path):
    result = _fly(tmp_path, BadAttitudeVehicle((0.0, 0.0, 0.0, 0.0)))
    assert result.aborted
    assert "ATTITUDE_QUATERNION q is not a unit quaternion (norm 0)" in result.abort_reason


class RogueCommanderTransport(FakeVehicleTransport):
    """The fake vehicle's link, on which system 42 sends an ARM_DISARM to the vehicle once."""

    def __init__(self, vehicle):
        super().__init__(vehicle)
        self.rogue = mavlink2.MAVLink(None, srcSystem=42, srcComponent=190)
        self.reads = 0

    def read(self) -> bytes:
        self.reads += 1
        if self.reads == 5000:
            self._to_gcs.appendleft(self.rogue.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(self.rogue))
        return super().read()


def test_another_system_commanding_the_vehicle_is_warned_about(tmp_path):
    mission = mission_from_dict(MISSION, "hostile_vehicle.yaml")
    transport = RogueCommanderTransport(FakeVehicle(spawn_ned_m=(0.0, -0.5, 0.0)))
    result = fly(mission, FlyOptions(transport=transport, out_dir=tmp_path / "run", dashboard=False, write_plots=False,
                                     quiet=True, display=_Silent()))
    assert not result.aborted
    warnings = json.loads((result.run_dir / "report.json").read_text())["warnings"]
    assert any("system 42 is commanding vehicle 1 too (it sent MAV_CMD_COMPONENT_ARM_DISARM)" in w for w in warnings), warnings


def test_a_short_fuzz_from_other_systems_changes_nothing(tmp_path):
    """3000 frames from every system id but the vehicle's, after one in four of its datagrams: the
    flight completes."""
    out = fuzz_flights(seed=3, frames=3000, out_dir=tmp_path, rate=0.25, sysid=ROGUE_SYSIDS)
    assert out.escaped == []
    assert out.frames == 3000 and out.completed == out.flights and not out.aborted


def test_a_short_fuzz_impersonating_the_vehicle_lands_with_named_reasons(tmp_path):
    """Frames claiming to be the vehicle (system 1): each flight completes or aborts with a reason
    that names what was wrong; none ends in an exception."""
    out = fuzz_flights(seed=4, frames=400, out_dir=tmp_path, rate=0.02, sysid=VEHICLE_SYSID)
    assert out.escaped == []
    assert out.frames == 400
    assert not any(kind.startswith("internal error") for kind in out.aborted), out.aborted
