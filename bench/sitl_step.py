"""Cost of one 500 Hz SITL step (wind + physics + sensors + onboard control), in microseconds.

The vehicle hovers in OFFBOARD on the jet world at the edge of the jet (the worst case for the
wind model: every rotor sits in the shear layer), held there by a 50 Hz PD loop that stands in
for the ground station and is not timed. Prints the median over many steps, a breakdown per
part (each part replayed alone on the recorded inputs), the real-time factor 2000 us / cost and
the machine's load average before and after (the machine may be shared).

    python bench/sitl_step.py [--steps N] [--world NAME] [--profile] [--opcodes]

``--opcodes`` also counts the bytecode instructions one step executes, per function, and its
float operations (BINARY_OP): a measure of the work that other processes on the machine cannot
disturb (the tracer makes those steps slow; they are not timed).
"""

from __future__ import annotations

import argparse
import cProfile
import collections
import dis
import math
import os
import platform
import pstats
import statistics
import subprocess
import sys
import time

from sitl_vehicle.autopilot.quat import quat_from_thrust_dir_yaw
from sitl_vehicle.params import load_params
from sitl_vehicle.physics.dynamics import Quadrotor
from sitl_vehicle.physics.sensors import Imu, MocapPose, RotorVibration
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator

HOVER_NED_M = (0.0, -0.12, -1.0)   # 0.30 m downstream of the exit, in the jet's shear layer
TARGET_US = 20.0


def _cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _offboard_setpoint(sim: Simulator, target_ned_m) -> tuple:
    """A 50 Hz PD position loop on the vehicle's reported state (stands in for the ground station)."""
    s = sim.snapshot()
    p = sim.params
    kp, kd = 6.0, 4.0
    a = [kp * (t - x) - kd * v for t, x, v in zip(target_ned_m, s.pos_ned_m, s.vel_ned_m_s)]
    f = (p.mass_kg * a[0], p.mass_kg * a[1], p.mass_kg * (a[2] - p.gravity_m_s2))
    n = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
    q = quat_from_thrust_dir_yaw((f[0] / n, f[1] / n, f[2] / n), 0.0)
    return q, min(n / p.max_thrust_total_n, 1.0)


def fly_to_hover(world_name: str, seed: int) -> Simulator:
    params = load_params()
    sim = Simulator(params, load_world(world_name, seed=seed), seed=seed,
                    spawn_ned_m=(HOVER_NED_M[0], HOVER_NED_M[1], 0.0))
    for _ in range(10):
        sim.set_attitude_target((1.0, 0.0, 0.0, 0.0), 0.0)
        for _ in range(10):
            sim.step()
    if not sim.set_mode(6).accepted or not sim.arm(True).accepted:
        raise SystemExit("bench/sitl_step.py: could not enter OFFBOARD and arm")
    for _ in range(150):          # 3 s: take off and settle at the hover point
        sim.set_attitude_target(*_offboard_setpoint(sim, HOVER_NED_M))
        for _ in range(10):
            sim.step()
    return sim


def time_steps(sim: Simulator, steps: int) -> list[float]:
    """Per-step wall time (us) of sim.step() (the 50 Hz setpoint computation is not timed)."""
    costs = [0.0] * steps
    clock = time.perf_counter_ns
    step = sim.step
    for k in range(steps):
        if k % 10 == 0:
            sim.set_attitude_target(*_offboard_setpoint(sim, HOVER_NED_M))
        t0 = clock()
        step()
        costs[k] = (clock() - t0) * 1e-3
    return costs


def record_inputs(sim: Simulator, steps: int) -> tuple[list[tuple], list[tuple]]:
    """Motor commands and states of ``steps`` further steps, to replay the parts alone."""
    cmds, states = [], []
    d = sim.dynamics
    for k in range(steps):
        if k % 10 == 0:
            sim.set_attitude_target(*_offboard_setpoint(sim, HOVER_NED_M))
        cmds.append(tuple(sim._motor_cmd))
        states.append((tuple(d.pos_ned_m), tuple(d.vel_ned_m_s), tuple(d.q_wxyz), tuple(d.rate_frd_rad_s),
                       tuple(d.motor_thrust_n), sim.t_s))
        sim.step()
    return cmds, states


def block_medians(costs: list[float], block: int = 1000) -> list[float]:
    """Median of each block of ``block`` steps (other processes on the machine make single
    medians wander; the smallest block median is the cost on an unloaded core)."""
    return [statistics.median(costs[i:i + block]) for i in range(0, len(costs) - block + 1, block)]


def replay_parts(world_name: str, seed: int, cmds, states) -> dict[str, float]:
    """Median cost (us) of each part, replayed alone on the recorded inputs."""
    params = load_params()
    world = load_world(world_name, seed=seed)
    quad = Quadrotor(params, world)
    clock = time.perf_counter_ns
    dt = Simulator.DT_S
    phys, wind, imu_c, mocap_c, vib_c = [], [], [], [], []
    imu = Imu(params, seed)
    mocap = MocapPose(params, seed)
    vib = RotorVibration(params, seed) if params.imu_vibration_enabled else None
    sf = (0.0, 0.0, -params.gravity_m_s2)
    for k, (cmd, (pos, vel, q, rate, thr, t)) in enumerate(zip(cmds, states)):
        quad.pos_ned_m[:] = pos
        quad.vel_ned_m_s[:] = vel
        quad.q_wxyz[:] = q
        quad.rate_frd_rad_s[:] = rate
        quad.motor_thrust_n[:] = thr
        t0 = clock()
        world.wind.advance(t, dt)
        t1 = clock()
        info = quad.step(t, dt, cmd)
        t2 = clock()
        imu.sample(t + dt, dt, info.specific_force_frd_m_s2, quad.rate_frd_rad_s)
        t3 = clock()
        wind.append((t1 - t0) * 1e-3)
        phys.append((t2 - t1) * 1e-3)
        imu_c.append((t3 - t2) * 1e-3)
        if vib is not None:
            t5 = clock()
            vib.sample(dt, info.motor_thrust_mean_n)
            vib_c.append((clock() - t5) * 1e-3)
        if k % 5 in (0, 2):       # 2 mocap samples per 5 steps
            t4 = clock()
            mocap.sample(t, pos, q)
            mocap_c.append((clock() - t4) * 1e-3)
    parts = {
        "wind advance": min(block_medians(wind, 500)),
        "dynamics (incl. wind at 5 points)": min(block_medians(phys, 500)),
        "IMU sample": min(block_medians(imu_c, 500)),
        "mocap sample (x 0.4)": 0.4 * min(block_medians(mocap_c, 500)),
    }
    if vib_c:
        parts["rotor vibration sample"] = min(block_medians(vib_c, 500))
    return parts


def count_opcodes(sim: Simulator, steps: int = 200) -> tuple[collections.Counter, collections.Counter]:
    """Bytecode instructions per step: by function (qualified name) and by opcode name."""
    by_fn: collections.Counter = collections.Counter()
    by_op: collections.Counter = collections.Counter()
    names = dis.opname

    def local(frame, event, arg):
        if event == "opcode":
            code = frame.f_code
            by_fn[code.co_qualname] += 1
            by_op[names[code.co_code[frame.f_lasti]]] += 1
        return local

    def trace(frame, event, arg):
        frame.f_trace_opcodes = True
        frame.f_trace_lines = False
        return local

    for k in range(steps):
        if k % 10 == 0:
            sim.set_attitude_target(*_offboard_setpoint(sim, HOVER_NED_M))
        sys.settrace(trace)
        try:
            sim.step()
        finally:
            sys.settrace(None)
    for c in (by_fn, by_op):
        for key in c:
            c[key] /= steps
    return by_fn, by_op


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--world", default="jet")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", action="store_true", help="also print a cProfile of the steps")
    ap.add_argument("--opcodes", action="store_true",
                    help="also count the bytecode instructions of one step, per function")
    args = ap.parse_args()

    load_before = os.getloadavg()
    sim = fly_to_hover(args.world, args.seed)
    costs = time_steps(sim, args.steps)
    blocks = block_medians(costs)
    total = min(blocks)
    cmds, states = record_inputs(sim, 5000)
    parts = replay_parts(args.world, args.seed, cmds, states)
    outside = sum(parts.values())
    s = sim.snapshot()
    err = math.dist(s.true_pos_ned_m, HOVER_NED_M)

    load_after = os.getloadavg()
    print(f"machine: {_cpu_model()}, {os.cpu_count()} CPUs, Python {platform.python_version()} "
          f"({platform.python_implementation()}); load average {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after")
    print(f"world {args.world}, hovering in OFFBOARD at {HOVER_NED_M} (error at the end {err * 100:.1f} cm), "
          f"{args.steps} steps")
    print(f"step cost: {total:.1f} us (smallest median of {len(blocks)} blocks of 1000 steps; "
          f"overall median {statistics.median(costs):.1f} us, largest block median {max(blocks):.1f} us)")
    for name, v in parts.items():
        print(f"  {name:36s} {v:6.1f} us")
    print(f"  {'onboard control (the rest)':36s} {total - outside:6.1f} us")
    print(f"real-time factor: {2000.0 / total:.0f}x (target >= {2000.0 / TARGET_US:.0f}x, "
          f"{'met' if total <= TARGET_US else 'NOT met'})")

    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        for k in range(5000):
            if k % 10 == 0:
                sim.set_attitude_target(*_offboard_setpoint(sim, HOVER_NED_M))
            sim.step()
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)

    if args.opcodes:
        by_fn, by_op = count_opcodes(sim)
        print(f"bytecode instructions per step: {sum(by_fn.values()):.0f}, of them float and int "
              f"operations (BINARY_OP) {by_op['BINARY_OP']:.0f}, calls {by_op['CALL']:.0f}")
        for name, n in by_fn.most_common(20):
            print(f"  {n:7.1f}  {name}")


if __name__ == "__main__":
    main()
