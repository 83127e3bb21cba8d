description: >
  Light outdoor breeze: 2 m/s mean wind from the west (blowing east) with MIL-F-8785C
  low-altitude Dryden turbulence at the 1 m flight altitude (sigma_w = 0.1 W20).
air_density_kg_m3: 1.204
wind:
  - type: dryden
    mean_wind_ned_m_s: [0.0, 2.0, 0.0]
    intensity_m_s: 0.2        # sigma_w = 0.1 x W20 with W20 = 2 m/s
    scale_length_m: 1.0       # L_w = h = 1 m altitude
