description: >
  A flow whose force along the route is mainly vertical: the nozzle of jet.yaml on a stand,
  turned to blow straight up, its exit 0.30 m below the middle of the default east-west route
  (A = [0, -1.25, -1], B = [0, 1.25, -1]). The route crosses the jet axis 0.30 m from the exit,
  inside the potential core (x/D = 2), as in jet.yaml: the vehicle meets a 6 m/s updraft 0.155 m
  wide, which pushes it up through the rotors' axial-inflow thrust change and its body drag.
air_density_kg_m3: 1.204
wind:
  - type: jet
    exit_center_ned_m: [0.0, 0.0, -0.70]    # 0.30 m below the route's middle (the route flies at 1 m)
    direction_ned: [0.0, 0.0, -1.0]         # blowing up
    exit_diameter_m: 0.15                   # the nozzle of jet.yaml (docs/physics.md "Packaged worlds")
    exit_speed_m_s: 6.0
    turbulence_intensity: 0.07
