#!/usr/bin/env python3
"""Hover the windback SITL (or PX4 SITL) with nothing but pymavlink: arm, OFFBOARD, climb, hover, land.

Start the vehicle first, then run this script:

    sitl --world still                  # terminal 1 (add --lockstep to run as fast as possible)
    python examples/pymavlink_hover.py  # terminal 2

It listens where the vehicle's offboard API link arrives (``udpin:127.0.0.1:14540`` by default),
reads the vehicle's mass and maximum thrust through the parameter protocol to find the hover
thrust, streams SET_ATTITUDE_TARGET (level attitude, collective thrust from a small altitude
PD loop on LOCAL_POSITION_NED), switches to OFFBOARD (PX4 custom main mode 6), arms, climbs to
``--altitude`` metres, hovers ``--hover-s`` seconds, commands MAV_CMD_NAV_LAND and waits for the
disarm. One setpoint goes out per LOCAL_POSITION_NED received, so the same script drives a
real-time vehicle at its stream rate and a lockstep one at 50 Hz of simulated time.
Exit status 0 when the vehicle hovered within ``--tolerance`` metres and landed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from pymavlink import mavutil

M = mavutil.mavlink
PX4_OFFBOARD_MAIN_MODE = 6  # PX4 custom main mode, DO_SET_MODE param2
GRAVITY_M_S2 = 9.81
ALT_KP_S2 = 4.0  # altitude loop natural frequency 2 rad/s: well inside the vehicle's thrust bandwidth
ALT_KD_S = 4.0  # damping ratio 1
IGNORE_BODY_RATES = 0b0000_0111  # SET_ATTITUDE_TARGET type_mask: attitude + thrust only


def read_param(conn, name: str, timeout_s: float = 5.0) -> float:
    conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None and m.param_id == name:
            return float(m.param_value)
    raise SystemExit(f"no PARAM_VALUE for {name} within {timeout_s} s")


def command(conn, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None and m.command == cmd:
            return m.result
    raise SystemExit(f"no COMMAND_ACK for command {cmd}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="udpin:127.0.0.1:14540")
    ap.add_argument("--altitude", type=float, default=0.5, help="hover height above the start, m")
    ap.add_argument("--hover-s", type=float, default=5.0, help="hover duration, vehicle seconds")
    ap.add_argument("--tolerance", type=float, default=0.05, help="allowed altitude error in the hover, m")
    args = ap.parse_args(argv)

    conn = mavutil.mavlink_connection(args.connect, source_system=255, source_component=190)
    if conn.wait_heartbeat(timeout=10) is None:
        print(f"no heartbeat on {args.connect}", file=sys.stderr)
        return 3
    mass_kg = read_param(conn, "VEH_MASS_KG")
    max_thrust_n = read_param(conn, "VEH_THR_MAX_N")
    hover_norm = mass_kg * GRAVITY_M_S2 / max_thrust_n
    print(f"vehicle: {mass_kg:.3f} kg, {max_thrust_n:.2f} N maximum thrust, hover thrust {hover_norm:.3f}")

    def send(thrust_norm: float, t_ms: int) -> None:
        thrust_norm = min(max(thrust_norm, 0.0), 1.0)
        # Keyword thrust_body is absent on purpose: a tenth positional argument would be taken
        # by pymavlink 2.4.50 as force_mavlink1.
        conn.mav.set_attitude_target_send(t_ms, 1, 1, IGNORE_BODY_RATES, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                          thrust_norm)

    send(0.0, 0)  # in lockstep the first setpoint starts the vehicle's clock
    start_d_m = None
    stage, stage_t_s, t_s = "stream", 0.0, 0.0
    worst_hover_err_m = 0.0
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=1.0)
        if m is None:
            send(0.0, int(t_s * 1000))
            continue
        if m.get_type() == "STATUSTEXT":
            print(f"vehicle: {m.text}")
            continue
        if m.get_type() == "HEARTBEAT":
            armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if stage == "land" and not armed:
                print(f"landed and disarmed; worst altitude error in the hover {worst_hover_err_m * 100:.1f} cm")
                return 0 if worst_hover_err_m <= args.tolerance else 1
            continue
        t_s = m.time_boot_ms / 1000.0
        if start_d_m is None:
            start_d_m, stage_t_s = m.z, t_s
        target_d_m = start_d_m - args.altitude
        err_d_m = m.z - target_d_m
        # NED: below the target err_d_m > 0, so thrust m (g + kp e + kd v_d) pushes up.
        climb = hover_norm * (1.0 + (ALT_KP_S2 * err_d_m + ALT_KD_S * m.vz) / GRAVITY_M_S2)
        if stage == "stream" and t_s - stage_t_s > 0.2:  # PX4 wants a setpoint stream before OFFBOARD
            if command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_OFFBOARD_MAIN_MODE) != 0:
                print("OFFBOARD refused", file=sys.stderr)
                return 1
            if command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
                print("arming refused", file=sys.stderr)
                return 1
            print("OFFBOARD, armed: climbing")
            stage, stage_t_s = "climb", t_s
        elif stage == "climb" and t_s - stage_t_s > 3.0:
            stage, stage_t_s = "hover", t_s
            print(f"hovering at {-err_d_m + args.altitude:.3f} m")
        elif stage == "hover":
            worst_hover_err_m = max(worst_hover_err_m, abs(err_d_m))
            if t_s - stage_t_s >= args.hover_s:
                command(conn, M.MAV_CMD_NAV_LAND)
                print("landing")
                stage, stage_t_s = "land", t_s
        send(climb if stage in ("climb", "hover") else 0.0, m.time_boot_ms)
    print("timed out", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
