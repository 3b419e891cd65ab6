"""PX4 emulator capacity: how many vehicles one emulator process serves at full telemetry rate.

For each vehicle count N, one emulator subprocess (``python -m hail_drivers.mavsdk.emulator --count N``,
GPS fix at boot) streams to N UDP sockets this script binds on 127.0.0.1 (base..base+N-1). A vehicle
sends to its configured port until something sends to it, so no heartbeat is needed. After a
warm-up, the script counts datagrams per vehicle over a window and reports the GLOBAL_POSITION_INT
rate (nominal ``--rate-hz``, 20) as median and minimum across vehicles, the total message rate, the
emulator's CPU% (utime + stime from /proc) and the receiver's own CPU% and kernel drops (to show the
receiver is not the bottleneck). The emulator's timers skip missed instants when it falls behind,
so an overloaded emulator shows up as lower rates, not as a backlog.

Each message is one datagram (pymavlink writes each packed frame to the link on its own), but the
receiver walks every MAVLink 2 frame in a datagram anyway and reads only the message id.

    python benchmarks/px4_emulator_capacity.py [--quick]
"""

from __future__ import annotations

import os
import selectors
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from _benchutil import flush, median, parse_args, print_header, stop_process

REPO = Path(__file__).resolve().parent.parent
LOOPBACK = "127.0.0.1"
RATE_HZ = 20.0  # the emulator's default --rate-hz
GPI_ID = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
OK_FRACTION = 0.95
PORT_BASES = range(21000, 32000, 500)  # below Linux's ephemeral range, where the emulator binds its own ports
CLK_TCK = os.sysconf("SC_CLK_TCK")


def bind_receivers(n: int) -> tuple[int, list[socket.socket]]:
    """N non-blocking UDP sockets on consecutive loopback ports; returns (base port, sockets)."""
    for base in PORT_BASES:
        socks: list[socket.socket] = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((LOOPBACK, base + i))
                s.setblocking(False)
            return base, socks
        except OSError:  # a port of this range is taken: try the next range
            for s in socks:
                s.close()
    raise RuntimeError(f"no free range of {n} UDP ports on {LOOPBACK}")


def cpu_s(pid: int) -> float:
    """utime + stime of a process, in seconds (fields 14 and 15 of /proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()  # the command name may hold spaces
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def kernel_drops(base: int, n: int) -> int:
    """Datagrams the kernel dropped on our sockets (full receive buffers), from /proc/net/udp."""
    drops = 0
    with open("/proc/net/udp") as f:
        next(f)
        for line in f:
            cols = line.split()
            host, port = cols[1].split(":")
            if host == "0100007F" and base <= int(port, 16) < base + n:
                drops += int(cols[-1])
    return drops


def drain(sel: selectors.BaseSelector, until: float, gpi: list[int], total: list[int]) -> None:
    """Receive until the monotonic time ``until``, counting frames per vehicle (index = socket's data)."""
    while (timeout := until - time.monotonic()) > 0:
        for key, _ in sel.select(timeout):
            sock, i = key.fileobj, key.data
            while True:
                try:
                    data = sock.recv(2048)
                except BlockingIOError:
                    break
                at = 0
                while at + 10 <= len(data) and data[at] == 0xFD:  # MAVLink 2 frames only (all the emulator sends)
                    total[i] += 1
                    if data[at + 7] | data[at + 8] << 8 | data[at + 9] << 16 == GPI_ID:
                        gpi[i] += 1
                    at += 12 + data[at + 1] + (13 if data[at + 2] & 1 else 0)  # header+crc, payload, signature


def measure(n: int, warmup_s: float, window_s: float) -> dict:
    base, socks = bind_receivers(n)
    sel = selectors.DefaultSelector()
    proc = None
    try:
        for i, s in enumerate(socks):
            sel.register(s, selectors.EVENT_READ, i)
        startup_timeout_s = 30.0
        proc = subprocess.Popen(
            [sys.executable, "-m", "hail_drivers.mavsdk.emulator", "--count", str(n), "--base-port", str(base),
             "--rate-hz", str(RATE_HZ), "--fix-delay", "0",
             "--duration", str(startup_timeout_s + warmup_s + window_s + 10)],  # a backstop if we die
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        gpi, total = [0] * n, [0] * n
        t_limit = time.monotonic() + startup_timeout_s
        while min(total) == 0:  # started: every vehicle has sent something
            if proc.poll() is not None or time.monotonic() > t_limit:
                raise RuntimeError(f"emulator for {n} vehicles did not start (exit status {proc.poll()})")
            drain(sel, time.monotonic() + 0.1, gpi, total)
        drain(sel, time.monotonic() + warmup_s, gpi, total)
        gpi, total = [0] * n, [0] * n
        drops0, emu0, rx0 = kernel_drops(base, n), cpu_s(proc.pid), time.process_time()
        t0 = time.monotonic()
        drain(sel, t0 + window_s, gpi, total)
        elapsed_s = time.monotonic() - t0
        emu_cpu_s, rx_cpu_s = cpu_s(proc.pid) - emu0, time.process_time() - rx0
        drops = kernel_drops(base, n) - drops0
    finally:
        if proc is not None:
            stop_process(proc)
        sel.close()
        for s in socks:
            s.close()
    rates_hz = [c / elapsed_s for c in gpi]
    return {"n": n, "median_hz": median(rates_hz), "min_hz": min(rates_hz), "total_msg_s": sum(total) / elapsed_s,
            "emu_cpu_pct": 100 * emu_cpu_s / elapsed_s, "rx_cpu_pct": 100 * rx_cpu_s / elapsed_s, "drops": drops}


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    counts = [1, 10, 50] if args.quick else [1, 10, 25, 50, 100, 150, 200, 250]
    warmup_s, window_s = (1.0, 2.0) if args.quick else (2.0, 5.0)
    print_header(f"PX4 emulator capacity: one emulator process, N vehicles, GLOBAL_POSITION_INT at {RATE_HZ:g} Hz "
                 f"nominal; warm-up {warmup_s:g} s, window {window_s:g} s")
    print(f"{'vehicles':>8} {'nominal Hz':>10} {'median Hz':>9} {'min Hz':>7} {'total msg/s':>11} "
          f"{'emulator CPU%':>13} {'receiver CPU%':>13} {'rx drops':>8}")
    best, dropped = None, False
    for n in counts:
        r = measure(n, warmup_s, window_s)
        print(f"{n:>8} {RATE_HZ:>10.1f} {r['median_hz']:>9.2f} {r['min_hz']:>7.2f} {r['total_msg_s']:>11.0f} "
              f"{r['emu_cpu_pct']:>13.0f} {r['rx_cpu_pct']:>13.0f} {r['drops']:>8}")
        flush()
        dropped = dropped or r["min_hz"] < OK_FRACTION * RATE_HZ
        if not dropped:  # the capacity is where rates first drop, not a lucky larger count after it
            best = n
    print()
    if best is None:
        print(f"no tested count keeps every vehicle's position rate >= {OK_FRACTION:.0%} of {RATE_HZ:g} Hz")
    else:
        print(f"largest tested count with every vehicle's position rate >= {OK_FRACTION:.0%} of {RATE_HZ:g} Hz "
              f"(and at every smaller count): {best} vehicles")


if __name__ == "__main__":
    main()
