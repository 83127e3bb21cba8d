"""Cost of the wire per 20 ms lockstep tick, and lockstep speed against a plain client.

Part 1, in one process: the server's lockstep advance (10 simulator steps, then the streams
that fell due, built, framed and sent as one datagram per link to sockets on 127.0.0.1) in a
loop on the `still` world, the vehicle armed. Reports per tick: the simulator's 10 steps, the
wire's building (snapshots, payloads, framing) and sending (wall time and CPU time of sendto).

Part 2, two processes: `sitl --lockstep` and a pymavlink client that sends one setpoint and
reads the bundle up to LOCAL_POSITION_NED, for N ticks; reports the real-time factor and the
vehicle's own summary line.

    python bench/wire_tick.py [--ticks N]
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import statistics
import subprocess
import sys
import time

from pymavlink import mavutil

from sitl_vehicle.params import load_params
from sitl_vehicle.physics.wind import load_world
from sitl_vehicle.simulator import Simulator
from sitl_vehicle.wire import link as link_module
from sitl_vehicle.wire.geo import GeoPoint, LocalProjection
from sitl_vehicle.wire.link import Link, LinkUrl
from sitl_vehicle.wire.server import VehicleServer


def in_process(ticks: int) -> dict[str, float]:
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in sinks:
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    sim = Simulator(load_params(), load_world("still"))
    sim.arm(True)
    api, gcs = (Link(name, LinkUrl("udpout", "127.0.0.1", s.getsockname()[1])) for name, s in zip(("api", "gcs"), sinks))
    server = VehicleServer(sim, api, gcs, LocalProjection(GeoPoint(47.397742, 8.545594, 488.0)), lockstep=True)
    send = {"wall": 0.0, "cpu": 0.0, "n": 0}
    original = link_module.Link._sendto

    def timed_sendto(self, data):
        w, c = time.perf_counter(), time.thread_time()
        original(self, data)
        send["wall"] += time.perf_counter() - w
        send["cpu"] += time.thread_time() - c
        send["n"] += 1
    link_module.Link._sendto = timed_sendto
    tally = server.tally
    parts: dict[str, list[float]] = {"tick": [], "sim": [], "build": [], "send": []}
    try:
        for _ in range(ticks):
            before = (tally.sim_step_s, tally.wire_step_s, tally.flush_s)
            t = time.perf_counter()
            server.advance(10)
            parts["tick"].append(time.perf_counter() - t)
            parts["sim"].append(tally.sim_step_s - before[0])
            parts["build"].append(tally.wire_step_s - before[1])
            parts["send"].append(tally.flush_s - before[2])
            for s in sinks:
                try:
                    while True:
                        s.recv(65535)
                except BlockingIOError:
                    pass
    finally:
        link_module.Link._sendto = original
    med = {k: statistics.median(v) * 1e6 for k, v in parts.items()}
    return {
        "tick_median_us": med["tick"],
        "sim_us": med["sim"],
        "build_us": med["build"],
        "flush_us": med["send"],
        "sendto_wall_us": send["wall"] / max(1, send["n"]) * 1e6,
        "sendto_cpu_us": send["cpu"] / max(1, send["n"]) * 1e6,
        "datagrams_per_tick": send["n"] / ticks,
        "messages_per_tick": (api.tx_messages + gcs.tx_messages) / ticks,
    }


def two_processes(ticks: int) -> tuple[float, str]:
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = conn.port.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "sitl_vehicle.wire.cli", "--lockstep", "--api-url",
                             f"udpout:127.0.0.1:{port}", "--gcs-url", "none"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert "sitl ready" in proc.stdout.readline()
        assert conn.wait_heartbeat(timeout=10) is not None
        t0 = time.perf_counter()
        for _ in range(ticks):
            conn.mav.set_attitude_target_send(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0)
            while True:
                m = conn.recv_match(blocking=True, timeout=5)
                if m is None:
                    raise RuntimeError("no LOCAL_POSITION_NED after a setpoint")
                if m.get_type() == "LOCAL_POSITION_NED":
                    break
        wall = time.perf_counter() - t0
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
        conn.close()
    summary = next((line for line in out.splitlines() if line.startswith("sitl stopped")), "")
    return ticks * 0.02 / wall, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1000)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f}")
    r = in_process(args.ticks)
    print(f"in one process, {args.ticks} ticks (medians per tick): total {r['tick_median_us']:.0f} us, simulator "
          f"{r['sim_us']:.0f} us, wire build {r['build_us']:.0f} us, send {r['flush_us']:.0f} us; "
          f"{r['messages_per_tick']:.1f} messages in {r['datagrams_per_tick']:.1f} datagrams per tick; "
          f"sendto {r['sendto_wall_us']:.1f} us wall, {r['sendto_cpu_us']:.1f} us CPU per call")
    factor, summary = two_processes(args.ticks)
    print(f"lockstep against a pymavlink client, {args.ticks} ticks: {factor:.1f} x real time")
    print(f"  vehicle: {summary}")


if __name__ == "__main__":
    main()
