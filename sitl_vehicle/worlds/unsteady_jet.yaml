description: >
  The jet of jet.yaml dropping to 30 % of its strength at t = 35 s, during the hold at B of the
  default mission, so the map recorded on the outbound no longer matches the return leg.
  Timing (docs/physics.md "Unsteady jet"): spawn [0, 0, 0], climb 1 m and transfer to A at
  0.5 m/s, settle 3 s (takeoff 8.5 s), outbound 2.5 m at 0.1 m/s (25.1 s), hold 2 s: the hold
  spans 33.6-35.6 s after arming, about 34.2-36.2 s of simulated time with the ~0.6 s of
  setpoint streaming, mode change and arming before it.
air_density_kg_m3: 1.204
wind:
  - type: jet
    exit_center_ned_m: [-0.30, 0.0, -1.0]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.15
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.07
    time_profile: {kind: step, at_s: 35.0, scale_after: 0.3}
