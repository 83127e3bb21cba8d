# The paper's jet experiment (section IV): a straight 2.5 m route across a 6 m/s jet, flown out
# at 0.1 m/s while the disturbance is recorded, and back at 1.0 m/s (10x faster) with the
# recorded force fed forward. `gcs fly missions/jet_roundtrip.yaml --sitl` flies it against the
# simulated vehicle in the jet world; without --sitl it connects to `connection`.
name: jet_roundtrip
connection: udpin:127.0.0.1:14540   # PX4's offboard API link (the vehicle sends here)
autopilot: px4
vehicle:                            # the paper's Table I airframe
  mass_kg: 0.154
  max_thrust_n: 4.6
sitl: {world: jet, seed: 1}
takeoff_altitude_m: 1.0
route:
  a_ned_m: [0.0, -1.25, -1.0]
  b_ned_m: [0.0, 1.25, -1.0]
outbound: {speed_m_s: 0.1}
hold_at_b_s: 2.0
return: {speed_m_s: 1.0, mode: map}
# controller, estimator: the method's defaults (docs/control.md)
map: {lookup: nearest, max_distance_m: 0.2}
safety:
  geofence_min_ned_m: [-2.0, -2.5, -2.5]
  geofence_max_ned_m: [2.0, 2.5, 0.5]
  max_tracking_error_m: 0.6
  link_timeout_s: 0.5
