# A SHORT version of jet_roundtrip for tests and quick demos: the same jet crossing on a 1.0 m
# route (A and B 0.5 m either side of the jet axis), out at 0.2 m/s, back at 1.0 m/s, a short
# hold. About 20 s of vehicle time instead of 40.
name: short_jet
autopilot: px4
vehicle: {mass_kg: 0.154, max_thrust_n: 4.6}
sitl: {world: jet, seed: 1}
takeoff_altitude_m: 1.0
route:
  a_ned_m: [0.0, -0.5, -1.0]
  b_ned_m: [0.0, 0.5, -1.0]
outbound: {speed_m_s: 0.2}
hold_at_b_s: 0.5
return: {speed_m_s: 1.0, mode: map}
safety:
  geofence_min_ned_m: [-2.0, -2.0, -2.5]
  geofence_max_ned_m: [2.0, 2.0, 0.5]
