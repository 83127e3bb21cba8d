# windback SITL vehicle parameters: the paper's 154 g quadrotor (Byun, Makiharju, Mueller, Table I).
# Every entry has a value, a unit and a source; docs/physics.md derives each value that is not
# taken directly from a source. Override any subset with `sitl --params FILE` (same keys; either
# this {value, unit, source} form or plain `key: value`).

mass_kg:
  value: 0.154
  unit: "kg"
  source: "paper Table I"
arm_length_m:
  value: 0.0585
  unit: "m"
  source: "paper Table I (centre of mass to rotor axis)"
prop_diameter_m:
  value: 0.0508
  unit: "m"
  source: "paper Table I (2 inch propellers)"
max_thrust_total_n:
  value: 4.6
  unit: "N"
  source: "paper Table I (sum of the four motors' limits)"
gravity_m_s2:
  value: 9.81
  unit: "m/s^2"
  source: "DESIGN frames and units (standard gravity, rounded)"

inertia_kg_m2:
  value: [1.5e-4, 1.5e-4, 2.8e-4]
  unit: "kg m^2 (principal Jxx, Jyy, Jzz, FRD)"
  source: "Crazyflie inertia (RotorPy crazyflie_params, RotorS crazyflie2.xacro) scaled by mass x arm^2; docs/physics.md \"Inertia\""

motor_time_constant_s:
  value: 0.02
  unit: "s"
  source: "RotorS crazyflie2.xacro (12.5 ms up, 25 ms down), mean of the two; docs/physics.md \"Motors\""
rotor_thrust_coeff_n_s2_rad2:
  value: 3.74e-8
  unit: "N/(rad/s)^2 (thrust = k * rotor speed^2)"
  source: "RotorPy crazyflie_params k_eta 2.3e-8 for 45 mm props scaled by D^4 (same thrust coefficient C_T); docs/physics.md \"Rotor speed\""
yaw_moment_coeff_m:
  value: 0.0055
  unit: "N m/N (reaction torque per newton of thrust)"
  source: "momentum theory with figure of merit 0.5 at hover; RotorS Crazyflie moment constant 5.96e-3 m; docs/physics.md \"Yaw reaction torque\""
rotor_drag_coeff_kg_rad:
  value: 1.475e-6
  unit: "N/((rad/s)(m/s)) = kg/rad (in-plane drag per rotor = -k * rotor speed * in-plane air speed)"
  source: "RotorPy crazyflie_params k_d 1.02506e-6 (Foerster 2015) scaled by D^3; docs/physics.md \"Rotor drag\""
rotor_inflow_coeff_kg_rad:
  value: 1.087e-6
  unit: "N/((rad/s)(m/s)) = kg/rad (axial force per rotor = -k * rotor speed * axial air speed)"
  source: "RotorPy crazyflie_params k_z 7.553e-7 scaled by D^3; docs/physics.md \"Thrust change with axial inflow\""
rotor_plane_z_frd_m:
  value: -0.01
  unit: "m (body z of the rotor plane relative to the centre of mass, FRD, negative = above)"
  source: "estimate for a small frame with the battery under the arms; docs/physics.md \"Geometry\""
body_drag_coeff:
  value: 1.0
  unit: "1 (dimensionless)"
  source: "bluff-body drag coefficient (Hoerner, Fluid-Dynamic Drag, 1965: cube about 1.05, flat plate normal to the flow about 1.17); docs/physics.md \"Body drag\""
body_area_frd_m2:
  value: [0.003, 0.003, 0.006]
  unit: "m^2 (projected area normal to body x, y, z)"
  source: "frame estimate (stack, battery, motors, arms of a 2-inch 154 g frame); docs/physics.md \"Body drag\""

imu_accel_noise_density_m_s2_rthz:
  value: 0.004
  unit: "m/s^2/sqrt(Hz)"
  source: "PX4 SITL gazebo imu plugin default (ADIS16448 x 2)"
imu_accel_bias_random_walk_m_s3_rthz:
  value: 0.006
  unit: "m/s^3/sqrt(Hz)"
  source: "PX4 SITL gazebo imu plugin default (ADIS16448 x 2)"
imu_accel_bias_correlation_time_s:
  value: 300.0
  unit: "s"
  source: "PX4 SITL gazebo imu plugin default"
imu_gyro_noise_density_rad_s_rthz:
  value: 3.3937e-4
  unit: "rad/s/sqrt(Hz)"
  source: "PX4 SITL gazebo imu plugin default (2 x 35 deg/h/sqrt(Hz))"
imu_gyro_bias_random_walk_rad_s2_rthz:
  value: 3.8785e-5
  unit: "rad/s^2/sqrt(Hz)"
  source: "PX4 SITL gazebo imu plugin default (2 x 4 deg/h/sqrt(h) per second)"
imu_gyro_bias_correlation_time_s:
  value: 1000.0
  unit: "s"
  source: "PX4 SITL gazebo imu plugin default"
mocap_pos_noise_m:
  value: 0.001
  unit: "m (standard deviation per axis)"
  source: "typical motion-capture position noise (sub-millimetre to 1 mm); DESIGN"
mocap_att_noise_deg:
  value: 0.1
  unit: "deg (standard deviation per axis of a small rotation)"
  source: "typical motion-capture attitude noise; DESIGN"
mocap_rate_hz:
  value: 200.0
  unit: "Hz"
  source: "paper section IV.A (position estimate at 200 Hz)"

prop_blade_count:
  value: 2
  unit: "1 (blades per propeller)"
  source: "two-blade 2-inch propellers; the blade-pass harmonic is blades x the rotor frequency; docs/physics.md \"Vibration\""
imu_vibration_enabled:
  value: true
  unit: "true/false"
  source: "a flying multirotor's accelerometer carries its rotors' vibration; sitl --vibration / --no-vibration override it; docs/physics.md \"Vibration\""
imu_vib_imbalance_at_hover_m_s2:
  value: 0.57
  unit: "m/s^2 (per rotor, amplitude of the once-per-revolution in-plane acceleration at hover rotor speed; grows with rotor speed squared)"
  source: "ISO 1940-1 balance grade G 16 at the maximum rotor speed, 3 g rotating mass per rotor, over the 154 g vehicle; docs/physics.md \"Vibration\""
imu_vib_blade_pass_at_hover_m_s2:
  value: 0.12
  unit: "m/s^2 (per rotor, amplitude of the axial acceleration at blade-pass frequency at hover; grows with rotor speed squared)"
  source: "5 % thrust ripple per rotor at blade passage (estimate) over the 154 g vehicle; docs/physics.md \"Vibration\""
imu_vib_broadband_density_m_s2_rthz:
  value: 0.035
  unit: "m/s^2/sqrt(Hz) per axis at hover thrust (scales with the total thrust)"
  source: "PX4 EKF2_ACC_NOISE default 0.35 m/s^2 per 10 ms EKF step (the in-flight accelerometer noise PX4's estimator is tuned for) as a density, 0.35 x sqrt(0.01 s); docs/physics.md \"Vibration\""

# Used only when a real firmware flies windback's physics (sitl --firmware):
baro_noise_pa:
  value: 1.0
  unit: "Pa (standard deviation of each pressure sample)"
  source: "PX4-SITL_gazebo-classic gazebo_barometer_plugin (1 Pa RMS)"
mag_noise_density_gauss_rthz:
  value: 4.0e-4
  unit: "gauss/sqrt(Hz) per axis"
  source: "PX4-SITL_gazebo-classic gazebo_magnetometer_plugin kDefaultNoiseDensity"
rotor_layout_xy_frd_m:
  value: []
  unit: "m (x, y body FRD per rotor, PX4 order); [] = the symmetric quad X of arm_length_m"
  source: "paper Table I gives the arm length only: the symmetric layout (airframes/iris.yaml sets an explicit one)"
motor_cmd_speed_scale_rad_s:
  value: 0.0
  unit: "rad/s per unit of a firmware's normalized motor output; 0 = the speed of maximum thrust"
  source: "a motor output of 1 is full thrust, 0 no rotation (docs/physics.md \"Firmware actuator outputs\")"
motor_armed_idle_speed_rad_s:
  value: 0.0
  unit: "rad/s added while armed"
  source: "no idle speed of its own: a firmware's idle output (PX4, ArduPilot MOT_SPIN_ARM) sets it"
