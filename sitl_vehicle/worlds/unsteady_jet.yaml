description: >
  The jet of jet.yaml dropping to 30 % of its strength at t = 34 s, between the legs of the
  default mission (takeoff about 8 s, outbound 2.5 m at 0.1 m/s about 25 s, hold at B 2 s:
  the hold spans about 33-35 s), so the recorded map no longer matches the return leg.
air_density_kg_m3: 1.204
wind:
  - type: jet
    exit_center_ned_m: [-0.30, 0.0, -1.0]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.15
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.07
    time_profile: {kind: step, at_s: 34.0, scale_after: 0.3}
