description: Still air, no wind (reference for the wind-induced error).
air_density_kg_m3: 1.204     # dry air at 20 degC, 101.325 kPa (ISA sea-level pressure)
wind: []
