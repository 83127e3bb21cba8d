# The gain of `map` over `baseline` against the return speed and the jet's strength: the jet
# crossing returned at 0.5 to 3 m/s through a jet of 2 to 8 m/s at its exit, 3 seeds per point
# (6 x 4 points x 12 flights: about 20 minutes with --jobs 2 on a 2-core machine; results in
# docs/benchmarks.md "A sweep"). The jet's exit speed is a world
# parameter, so the world is given as its file; the sweep writes one world per exit speed.
#   gcs sweep missions/sweeps/return_speed_x_jet_speed.yaml --out runs/sweep_speed_x_jet
name: return_speed_x_jet_speed
mission: ../jet_roundtrip.yaml
world: ../../sitl_vehicle/worlds/jet.yaml
grid:
  return_speed_m_s: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
  jet_exit_speed_m_s: [2.0, 4.0, 6.0, 8.0]
repeats: 3
