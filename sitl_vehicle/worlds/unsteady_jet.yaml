description: >
  The jet of jet.yaml dropping to 30 % of its strength at t = 32.3 s, during the hold at B of the
  default mission, so the map recorded on the outbound no longer matches the return leg.
  Timing (docs/physics.md "Unsteady jet"): the vehicle spawns on the ground below A (as
  `gcs fly --sitl` places it), climbs 1 m and settles (takeoff 5.6 s), flies the outbound 2.5 m
  at 0.1 m/s (25.1 s) and holds 2 s: the hold spans 30.7-32.7 s after arming, about
  31.3-33.3 s of simulated time with the ~0.56 s of setpoint streaming, mode change and arming
  before it.
air_density_kg_m3: 1.204
wind:
  - type: jet
    exit_center_ned_m: [-0.30, 0.0, -1.0]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.15
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.07
    time_profile: {kind: step, at_s: 32.3, scale_after: 0.3}
