description: >
  The paper's jet rig (jet.yaml) scaled to the 3DR Iris (airframes/iris.yaml), the airframe PX4
  and ArduPilot firmware fly on windback's physics. Lengths scale with the vehicle's rotor-tip
  span, 0.750 m against the paper vehicle's 0.168 m (L = 4.47); the exit speed is the one that
  gives the Iris the paper vehicle's disturbance per weight in the core, 1.15 m/s^2 (rotor drag
  plus body drag, docs/physics.md "Worlds for the firmware airframe"): 2.96 m/s. The route
  (A = [0, -2.5, -4.5], B = [0, 2.5, -4.5]) crosses the jet axis 2 D from the exit, inside the
  potential core, as in the paper.
air_density_kg_m3: 1.204     # dry air at 20 degC, 101.325 kPa
wind:
  - type: jet
    exit_center_ned_m: [-1.34, 0.0, -4.5]   # 0.30 m x L south of the route, at the route's altitude (1 m x L)
    direction_ned: [1.0, 0.0, 0.0]          # blowing north, across the route
    exit_diameter_m: 0.67                   # 0.15 m x L
    exit_speed_m_s: 2.96                    # same disturbance per weight as 6 m/s on the paper's vehicle
    turbulence_intensity: 0.07              # as jet.yaml
