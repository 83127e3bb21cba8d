# The paper's complex-flow experiment: the jet route with a quadrant of the nozzle blocked and an
# upward fan jet from the floor mixing in (sitl world `complex`). Same speeds as the jet mission:
# 0.1 m/s out while recording, 1.0 m/s back with the record fed forward (the paper: 14 % lower
# RMSE than the baseline there, against 43 % in the plain jet).
name: complex_roundtrip
connection: udpin:127.0.0.1:14540   # PX4's offboard API link (the vehicle sends here)
autopilot: px4
vehicle:                            # the paper's Table I airframe
  mass_kg: 0.154
  max_thrust_n: 4.6
sitl: {world: complex, seed: 1}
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
