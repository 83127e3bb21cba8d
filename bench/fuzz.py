"""Seeded fuzzing of both sides of the wire (issue 13, item 3): prints counts and what broke.

1. The SITL in this process, lockstep, hovering under a small offboard controller, while hostile
   frames from every system id but the controller's arrive on its API and GCS links (8 a tick):
   the largest distance from the hover point, handler errors, what the vehicle refused.
2. ``sitl`` as a process in real time, hostile frames from every system id (the controller's
   included) sent to the sockets its API and GCS links send from, as fast as one socket sends:
   HEARTBEATs seen by a passive client on the configured API port, during and after, and the
   vehicle's exit summary.
3. The ground station against a hostile vehicle (the in-process fake of its tests): frames from
   other systems, then frames impersonating the vehicle; flights completed, aborted (by reason),
   exceptions that escaped ``flight.fly``.

    python bench/fuzz.py [--frames N] [--seed S]     (default 100000 frames per part)
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "reliability"))

from hostile_frames import VEHICLE_INPUTS, HostileFrames  # noqa: E402
from hostile_sitl import FuzzedHover  # noqa: E402
from hostile_vehicle import ROGUE_SYSIDS, VEHICLE_SYSID, fuzz_flights  # noqa: E402


def machine() -> str:
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
            f"{platform.python_version()}, {platform.system()} {platform.release()}")


def part_hover(seed: int, frames: int) -> None:
    t0 = time.perf_counter()
    hover = FuzzedHover(seed)
    try:
        hover.take_off()
        settled_m = hover.error_m()
        out = hover.fuzz(seed + 1, frames)
        snap = hover.sim.snapshot()
    finally:
        hover.close()
    wall = time.perf_counter() - t0
    print(f"1. in-process SITL hover: {out.frames} frames over {out.ticks} ticks ({out.ticks * 0.02:.1f} s of vehicle "
          f"time, {wall:.1f} s wall); hover error {1000 * settled_m:.1f} mm before, at most "
          f"{1000 * out.max_error_m:.1f} mm while fuzzed; still armed in OFFBOARD: "
          f"{snap.armed and (snap.custom_mode >> 16) & 0xFF == 6}; handler errors {out.handler_errors}")
    print(f"   refused: {', '.join(f'{k} {v}' for k, v in sorted(out.rejected.items()))}")
    for line in out.errors_logged[:5]:
        print(f"   first errors: {line}")


def part_process(seed: int, frames: int) -> None:
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.05)
    gcs_sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs_sink.bind(("127.0.0.1", 0))
    proc = subprocess.Popen([sys.executable, "-m", "sitl_vehicle.wire.cli", "--api-url",
                             f"udpout:127.0.0.1:{client.getsockname()[1]}", "--gcs-url",
                             f"udpout:127.0.0.1:{gcs_sink.getsockname()[1]}"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    line = proc.stdout.readline()
    addrs = [(h, int(p)) for h, p in re.findall(r"\(from ([\d.]+):(\d+)\)", line)]
    heartbeats: list[float] = []
    stop = threading.Event()

    def listen() -> None:
        from pymavlink.dialects.v20 import common as mavlink
        rx = mavlink.MAVLink(None)
        rx.robust_parsing = True
        while not stop.is_set():
            try:
                data = client.recv(65535)
            except socket.timeout:
                continue
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    heartbeats.append(time.monotonic())

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    source = HostileFrames(seed, targets=VEHICLE_INPUTS)
    time.sleep(2.0)
    t0 = time.monotonic()
    for i in range(frames):
        _, frame = source.next()
        fuzzer.sendto(frame, addrs[i % len(addrs)])
        if i % 2000 == 1999:
            time.sleep(0.05)     # the socket's send buffer: let the vehicle read
    t1 = time.monotonic()
    time.sleep(5.0)
    t2 = time.monotonic()
    alive = proc.poll() is None
    proc.terminate()
    out, _ = proc.communicate(timeout=20)
    stop.set()
    listener.join(2)
    during = sum(t0 <= t < t1 for t in heartbeats)
    after = sum(t1 <= t < t2 for t in heartbeats)
    print(f"2. sitl process, real time: {frames} frames in {t1 - t0:.1f} s to its API and GCS sockets; alive "
          f"afterwards: {alive}; HEARTBEATs to the passive client on the API port: {during} during "
          f"(~{t1 - t0:.0f} expected), {after} in the {t2 - t1:.0f} s after")
    summary = [s for s in out.splitlines() if s.startswith("sitl stopped")]
    if summary:
        rejected = re.search(r"rejected inputs: (.*?); wire", summary[0])
        print(f"   vehicle's summary, rejected inputs: {rejected.group(1) if rejected else summary[0]}")
    errors = [s for s in out.splitlines() if "error handling" in s]
    print(f"   handler errors logged: {len(errors)}" + (f"; first: {errors[0]}" if errors else ""))
    for s in (client, gcs_sink, fuzzer):
        s.close()


def part_ground_station(seed: int, frames: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rogue = fuzz_flights(seed, frames, Path(tmp) / "rogue", rate=0.5, sysid=ROGUE_SYSIDS)
        t1 = time.perf_counter()
        imp_frames = max(1, frames // 5)
        imp = fuzz_flights(seed + 1, imp_frames, Path(tmp) / "impersonating", rate=0.02, sysid=VEHICLE_SYSID)
        t2 = time.perf_counter()
    print(f"3. ground station, frames from other systems: {rogue.frames} frames in {rogue.flights} flights "
          f"({t1 - t0:.0f} s): completed {rogue.completed}, aborted {dict(rogue.aborted) or 0}, exceptions "
          f"{len(rogue.escaped)}")
    print(f"   frames impersonating the vehicle: {imp.frames} frames in {imp.flights} flights ({t2 - t1:.0f} s): "
          f"completed {imp.completed}, aborted {dict(imp.aborted)}, exceptions {len(imp.escaped)}")
    if imp.first_abort:
        print(f"   first abort reason: {imp.first_abort}")
    for tb in (rogue.escaped + imp.escaped)[:2]:
        print("   escaped:", tb.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=13)
    args = p.parse_args()
    print(f"machine: {machine()}; seed {args.seed}")
    part_hover(args.seed, args.frames)
    part_process(args.seed, args.frames)
    part_ground_station(args.seed, args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
