"""windback SITL vehicle: a simulated PX4-like quadrotor in wind, speaking MAVLink over UDP."""
