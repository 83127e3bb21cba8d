# The paper's jet experiment flown by real ardupilot firmware on windback's physics, scaled to the
# 3DR Iris that the firmware's shipped gains fly (world jet_iris: lengths x 4.47, the paper's
# disturbance per weight; docs/physics.md "Worlds for the firmware airframe"). The route crosses
# the jet 2 D from its exit as in the paper; its ends lie 3.7 D either side of the axis (the
# paper's 8 D would take a 11 m route). Speeds scale as sqrt(L) (Froude): 0.1 -> 0.2 m/s out,
# 1.0 -> 2.0 m/s back.
#   gcs fly missions/jet_ardupilot_firmware.yaml --sitl        (inside unshare -n; docs/autopilot.md)
name: jet_ardupilot_firmware
connection: tcp:127.0.0.1:5760      # ArduPilot SITL's SERIAL0 (it boots when a client connects)
autopilot: ardupilot
vehicle:                            # the Iris of sitl_vehicle/airframes/iris.yaml
  mass_kg: 1.535
  max_thrust_n: 28.27
  rotor_drag_1_s: 0.366             # its rotor drag at hover, 4 k_d w_h / m (docs/physics.md)
sitl: {firmware: ardupilot, airframe: iris, world: jet_iris, seed: 1}
takeoff_altitude_m: 4.5
route:
  a_ned_m: [0.0, -2.5, -4.5]
  b_ned_m: [0.0, 2.5, -4.5]
outbound: {speed_m_s: 0.2}
hold_at_b_s: 3.0
return: {speed_m_s: 2.0, mode: map}
map: {lookup: nearest, max_distance_m: 0.9}    # 0.2 m x L
safety:
  geofence_min_ned_m: [-4.0, -5.0, -7.0]
  geofence_max_ned_m: [4.0, 5.0, 0.5]
  max_tracking_error_m: 1.5
  link_timeout_s: 0.5
