description: >
  The paper's complex flow (complex.yaml) scaled to the 3DR Iris as jet_iris.yaml scales the jet:
  lengths by the rotor-tip span ratio L = 4.47, speeds so that the disturbance per weight matches
  the paper vehicle's (docs/physics.md "Worlds for the firmware airframe"). The nozzle jet of
  jet_iris.yaml with its west quadrant blocked, and a fan on the floor blowing upward just east
  of the jet axis; the route at 4.5 m (1 m x L) meets the fan's flow at x/D = 8.3, as in the paper.
air_density_kg_m3: 1.204
wind:
  - type: jet
    exit_center_ned_m: [-1.34, 0.0, -4.5]
    direction_ned: [1.0, 0.0, 0.0]
    exit_diameter_m: 0.67
    exit_speed_m_s: 2.96
    turbulence_intensity: 0.07
    blocked_sector_deg: [45.0, 135.0]       # the west quadrant, as complex.yaml
  - type: jet
    exit_center_ned_m: [0.0, 1.12, 0.0]     # 0.25 m x L east of the jet axis, on the floor
    direction_ned: [0.0, 0.0, -1.0]         # blowing up
    exit_diameter_m: 0.54                   # 0.12 m x L
    # complex.yaml's fan blows 2.85 m/s upward at the route (its mean, docs/physics.md), 0.45 m/s^2
    # of vertical disturbance on the paper's vehicle (axial inflow plus body drag); the Iris gets
    # the same from 1.47 m/s, so the exit speed scales by 1.47 / 2.85 = 0.515 (the geometry in
    # diameters is the same)
    exit_speed_m_s: 2.06
    turbulence_intensity: 0.12
