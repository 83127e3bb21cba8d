description: >
  The paper's complex flow: the jet of jet.yaml with a quadrant of its exit blocked (the
  quadrant centred on west, the side the outbound leg enters from), plus a fan on the floor
  blowing upward just east of the jet axis, near the route, mixing with the nozzle flow.
air_density_kg_m3: 1.204
wind:
  - type: jet
    exit_center_ned_m: [-0.30, 0.0, -1.0]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.15
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.07
    # Angle about the jet axis, right-handed, 0 deg = down: for this north-pointing jet 90 deg is
    # west and 270 deg east. [45, 135] blocks the west quadrant.
    blocked_sector_deg: [45.0, 135.0]
  - type: jet
    exit_center_ned_m: [0.0, 0.25, 0.0]     # fan outlet on the floor, below the route, 0.25 m east of the jet axis
    direction_ned: [0.0, 0.0, -1.0]         # blowing up
    exit_diameter_m: 0.12                   # small desk-fan outlet
    exit_speed_m_s: 4.0                     # about 2.9 m/s upward at the 1 m route altitude (x/D = 8.3)
    turbulence_intensity: 0.12              # fan wake, more turbulent than the conditioned nozzle
