"""Physics of the simulated vehicle: rigid body and rotor aerodynamics (dynamics), wind worlds
(wind), IMU and motion capture (sensors), quaternion helpers (rotation). Pure math, no I/O
beyond reading world files in ``wind.load_world``. See docs/physics.md."""

from sitl_vehicle.physics.dynamics import Quadrotor, StepInfo
from sitl_vehicle.physics.sensors import Imu, MocapPose
from sitl_vehicle.physics.wind import World, WindField, WorldError, load_world, world_names

__all__ = ["Quadrotor", "StepInfo", "Imu", "MocapPose", "World", "WindField", "WorldError",
           "load_world", "world_names"]
