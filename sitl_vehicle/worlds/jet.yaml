description: >
  The paper's rig: a round nozzle jet blowing north across the default east-west route
  (A = [0, -1.25, -1], B = [0, 1.25, -1]); the route crosses the jet axis 0.30 m from the exit,
  inside the potential core (x/D = 2), where the mean speed is the exit speed, 6 m/s.
air_density_kg_m3: 1.204     # dry air at 20 degC, 101.325 kPa
wind:
  - type: jet
    exit_center_ned_m: [-0.30, 0.0, -1.0]   # 0.30 m south of the route, at the route's 1 m altitude
    direction_ned: [1.0, 0.0, 0.0]          # blowing north, across the route
    exit_diameter_m: 0.15                   # 30 cm = 2 D lies in the potential core (docs/physics.md)
    exit_speed_m_s: 6.0                     # paper: up to 6 m/s at 30 cm from the exit
    turbulence_intensity: 0.07              # fan-driven nozzle, 5-10 % (docs/physics.md)
