"""Onboard autopilot of the simulated vehicle: estimate, commander, position hold, attitude, rates, torque observer, mixer."""
