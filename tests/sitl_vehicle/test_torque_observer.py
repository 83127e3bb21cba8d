"""Onboard disturbance-torque estimate (paper section 3.A): synthetic rigid-body signals with a
known answer, and a known torque injected into the real dynamics in closed-loop hover."""

import math

import pytest

from sitl_vehicle.autopilot.quat import Vec3
from sitl_vehicle.autopilot.torque_observer import TorqueObserver
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator

from offboard import altitude_hold_thrust, arm_in_offboard

J = (1.5e-4, 1.5e-4, 2.8e-4)
DT = 0.002


def _spin_up(obs, tau_d, tau_p_of_k, steps, omega0=(0.0, 0.0, 0.0)):
    """Integrate the rigid body J omega_dot = tau_p + tau_d - omega x J omega (gyroscopic term at
    the mid-step rate, by fixed-point iteration) and feed the observer; returns the last estimate."""
    w = list(omega0)
    obs.update(tuple(w), (0.0, 0.0, 0.0))
    jx, jy, jz = J
    for k in range(steps):
        tp = tau_p_of_k(k)
        nw = list(w)
        for _ in range(4):
            mx, my, mz = ((a + b) * 0.5 for a, b in zip(w, nw))
            gyro = ((jz - jy) * my * mz, (jx - jz) * mz * mx, (jy - jx) * mx * my)
            nw = [w[i] + DT * (tp[i] + tau_d[i] - gyro[i]) / J[i] for i in range(3)]
        w = nw
        est = obs.update(tuple(w), tp)
    return est


def test_constant_torque_is_recovered_exactly_without_noise():
    obs = TorqueObserver(J, DT, 10.0)
    tau_d = (2e-4, -1e-4, 5e-5)
    # 1 s = 10 time constants of each 10 Hz stage (1/(2 pi 10) = 16 ms): the residual is gone
    est = _spin_up(obs, tau_d, lambda k: (0.0, 0.0, 0.0), 500)
    assert est == pytest.approx(tau_d, rel=1e-4)


def test_a_manoeuvre_without_disturbance_is_not_a_disturbance():
    """tau_p swings the vehicle about x; the difference quotient of the gyro equals tau_p / J, so
    the residual J omega_dot - tau_p is zero and so is the estimate (filtered alike)."""
    obs = TorqueObserver(J, DT, 10.0)
    est = _spin_up(obs, (0.0, 0.0, 0.0), lambda k: (3e-3 * math.sin(2 * math.pi * 5.0 * k * DT), 0.0, 0.0), 400)
    assert max(abs(v) for v in est) < 1e-12


def test_filter_step_response_is_two_first_order_stages():
    """A torque switched on at t = 0: after one step each stage holds a = 1 - exp(-2 pi f dt) of
    its input, so the output holds a^2 after the first difference and 1 - (1-a)^n - n a (1-a)^n...
    checked at 1 and 2 steps by hand."""
    obs = TorqueObserver(J, DT, 10.0)
    a = 1.0 - math.exp(-2.0 * math.pi * 10.0 * DT)
    tau = (1e-3, 0.0, 0.0)
    e1 = _spin_up(obs, tau, lambda k: (0.0, 0.0, 0.0), 1)
    assert e1[0] == pytest.approx(a * a * 1e-3, rel=1e-9)
    obs2 = TorqueObserver(J, DT, 10.0)
    e2 = _spin_up(obs2, tau, lambda k: (0.0, 0.0, 0.0), 2)
    s1 = a + a * (1 - a)            # stage 1 after 2 samples (per unit torque)
    y = a * a                       # stage 2 after 1
    assert e2[0] == pytest.approx((y + a * (s1 - y)) * 1e-3, rel=1e-9)


class TorqueInjector:
    """Wraps the real Quadrotor and adds a constant body torque while airborne: after each step
    the body rate gains dt J^-1 tau_ext (an impulse per step, i.e. the torque held over it).
    The physics file is untouched."""

    def __init__(self, quad, torque_frd_nm: Vec3):
        self._quad = quad
        self.torque_frd_nm = torque_frd_nm
        self.enabled = False

    def __getattr__(self, name):
        return getattr(self._quad, name)

    def step(self, t_s, dt_s, motor_cmd_n):
        info = self._quad.step(t_s, dt_s, motor_cmd_n)
        if self.enabled and not info.on_ground:
            j = self._quad.params.inertia_kg_m2
            w = self._quad.rate_frd_rad_s
            for i in range(3):
                w[i] += dt_s * self.torque_frd_nm[i] / j[i]
        return info


def test_constant_torque_injected_in_the_dynamics_is_recovered_within_5_percent():
    """Hover in still air; switch on tau_ext and, once the estimate has settled (1 s >> the
    filter's 25 ms), its mean over 1 s must be tau_ext + the (tiny) true aerodynamic torque,
    within 5 % of |tau_ext|. The observer sees only the noisy, biased gyro."""
    tau_ext = (3e-3, -2e-3, 1e-3)
    params = load_params()
    holder = {}

    def wrap(quad):
        holder["inj"] = TorqueInjector(quad, tau_ext)
        return holder["inj"]

    sim = Simulator(params, load_world("still"), seed=5, wrap_dynamics=wrap)
    hover = params.weight_n / params.max_thrust_total_n
    level = (1.0, 0.0, 0.0, 0.0)
    arm_in_offboard(sim, setpoints=6)

    def fly(ticks):
        est, true_aero = [], []
        for _ in range(ticks):
            s = sim.snapshot()
            sim.set_attitude_target(level, altitude_hold_thrust(s, hover))
            for _ in range(10):
                sim.step()
                s = sim.snapshot()
                est.append(s.tau_d_est_frd_nm)
                true_aero.append(s.true_torque_frd_nm)
        return est, true_aero

    fly(100)                                   # take off, settle at 1 m
    assert not sim.landed
    holder["inj"].enabled = True
    fly(50)                                    # 1 s to settle
    est, aero = fly(50)                        # 1 s to average
    mean_est = [sum(e[i] for e in est) / len(est) for i in range(3)]
    mean_true = [tau_ext[i] + sum(a[i] for a in aero) / len(aero) for i in range(3)]
    err = math.dist(mean_est, mean_true)
    assert err <= 0.05 * math.sqrt(sum(v * v for v in tau_ext))
    # and the feedback cancels it: the vehicle stays level (tilt < 1 deg) despite tau_ext
    w, x, y, z = sim.dynamics.q_wxyz
    assert math.degrees(math.acos(1.0 - 2.0 * (x * x + y * y))) < 1.0
