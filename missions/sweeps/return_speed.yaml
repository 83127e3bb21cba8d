# How the gain of `map` over `baseline` depends on the return speed: the paper's jet crossing
# (missions/jet_roundtrip.yaml, 0.1 m/s out) returned at 0.5 to 3 m/s, 3 seeds per speed, each
# flight beside its still-air twin. 6 points x 12 flights; about 5 minutes with --jobs 2 on a
# 2-core machine. On this 2.5 m route the return's reference tops out near 2 m/s (its
# acceleration limit), so 2.5 and 3 m/s fly as 2 m/s (docs/benchmarks.md "A sweep").
#   gcs sweep missions/sweeps/return_speed.yaml --out runs/sweep_return_speed
# (docs/guide.md "gcs sweep" describes every key.)
name: return_speed
mission: ../jet_roundtrip.yaml        # relative to this file
grid:
  return_speed_m_s: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
repeats: 3                             # seeds 1, 2, 3 at every point
