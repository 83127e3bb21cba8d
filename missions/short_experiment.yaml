# A SHORT jet crossing for the experiment's tests and a quick look at `gcs experiment`: a 0.6 m
# route with A and B 0.3 m either side of the jet axis (the jet's core and shear layers lie
# within +-0.15 m of it), out at 0.3 m/s, back at 1.0 m/s, a short hold. About 15 s of vehicle
# time per flight, mostly the take-off and the landing; the controller, estimator and map are
# the method's defaults, as on the full missions.
name: short_experiment
autopilot: px4
vehicle: {mass_kg: 0.154, max_thrust_n: 4.6, motor_time_constant_s: 0.02}
sitl: {world: jet, seed: 1}
takeoff_altitude_m: 1.0
route:
  a_ned_m: [0.0, -0.3, -1.0]
  b_ned_m: [0.0, 0.3, -1.0]
outbound: {speed_m_s: 0.3}
hold_at_b_s: 0.5
return: {speed_m_s: 1.0, mode: map}
safety:
  geofence_min_ned_m: [-2.0, -2.0, -2.5]
  geofence_max_ned_m: [2.0, 2.0, 0.5]
