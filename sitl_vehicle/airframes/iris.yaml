# The 3DR Iris as PX4's and ArduPilot's Gazebo simulations model it: the airframe both firmwares
# ship tuned gains for (PX4 airframe 10016_none_iris / 10015_gazebo-classic_iris; ArduPilot
# Tools/autotest/default_params/gazebo-iris.parm). `sitl --firmware ... --params iris` flies it in
# windback's physics and wind. Values from PX4-SITL_gazebo-classic models/iris/iris.sdf.jinja
# unless the source says otherwise; docs/physics.md "The firmware airframe" derives the rest.
# Keys not listed here keep the packaged vehicle_params.yaml values (the IMU noise model is the
# same Gazebo plugin's default).

mass_kg:
  value: 1.535
  unit: "kg"
  source: "iris.sdf.jinja: base_link 1.5 + four rotors 0.005 + imu_link 0.015"
arm_length_m:
  value: 0.246
  unit: "m"
  source: "mean hub distance of the layout below, sqrt(0.13^2 + 0.21^2); the layout itself is explicit"
rotor_layout_xy_frd_m:
  value: [[0.13, 0.22], [-0.13, -0.20], [0.13, -0.22], [-0.13, 0.20]]
  unit: "m (x, y body FRD, PX4 order front-right, rear-left, front-left, rear-right)"
  source: "iris.sdf.jinja rotor_0..3 poses (FLU y negated), as PX4's CA_ROTOR*_PX/PY for the Iris"
rotor_plane_z_frd_m:
  value: -0.023
  unit: "m"
  source: "iris.sdf.jinja rotor poses z = 0.023 above base_link"
prop_diameter_m:
  value: 0.256
  unit: "m"
  source: "iris.sdf.jinja rotor collision cylinder radius 0.128 (10-inch propellers)"
max_thrust_total_n:
  value: 28.2656
  unit: "N"
  source: "4 x motorConstant 5.84e-6 x maxRotVelocity 1100^2"
inertia_kg_m2:
  value: [0.029125, 0.029125, 0.055225]
  unit: "kg m^2 (principal Jxx, Jyy, Jzz, FRD)"
  source: "iris.sdf.jinja base_link inertia (the rotors' own inertia is below 0.3 %)"
motor_time_constant_s:
  value: 0.01875
  unit: "s"
  source: "iris.sdf.jinja timeConstantUp 0.0125, timeConstantDown 0.025, mean of the two (as the packaged file)"
rotor_thrust_coeff_n_s2_rad2:
  value: 5.84e-6
  unit: "N/(rad/s)^2"
  source: "iris.sdf.jinja motorConstant"
yaw_moment_coeff_m:
  value: 0.06
  unit: "N m/N"
  source: "iris.sdf.jinja momentConstant"
rotor_drag_coeff_kg_rad:
  value: 1.75e-4
  unit: "kg/rad (in-plane drag per rotor = -k * rotor speed * in-plane air speed)"
  source: "iris.sdf.jinja rotorDragCoefficient (gazebo_motor_model: -|w| k v_perp, the same law as windback's)"
rotor_inflow_coeff_kg_rad:
  value: 1.289e-4
  unit: "kg/rad (axial force per rotor = -k * rotor speed * axial air speed)"
  source: "Gazebo's motor model has none; the packaged file's ratio k_z / k_d = 0.737 (RotorPy crazyflie k_z / k_d) times the drag coefficient above"
body_drag_coeff:
  value: 1.0
  unit: "1"
  source: "bluff-body drag coefficient, as the packaged file (Hoerner 1965)"
body_area_frd_m2:
  value: [0.02, 0.02, 0.06]
  unit: "m^2 (projected area normal to body x, y, z)"
  source: "estimate: hub, battery and arms fill about 40 % of the 0.47 x 0.11 m side and 27 % of the 0.47 x 0.47 m top of iris.sdf.jinja's collision box"
imu_vibration_enabled:
  value: false
  unit: "true/false"
  source: "Gazebo's Iris has no vibration model, and the firmware gains were tuned without one; the packaged amplitudes are per the 154 g vehicle"
motor_cmd_speed_scale_rad_s:
  value: 1000.0
  unit: "rad/s per unit of normalized motor output"
  source: "iris.sdf.jinja gazebo_mavlink_interface channel input_scaling 1000 (w = (u + 0) x 1000 + 100)"
motor_armed_idle_speed_rad_s:
  value: 100.0
  unit: "rad/s"
  source: "iris.sdf.jinja gazebo_mavlink_interface channel zero_position_armed"
