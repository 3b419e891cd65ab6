"""Crazyflie emulator capacity: the log rate each emulated Crazyflie sustains as the count grows.

For each count N (1, 10, 25, 50), one emulator subprocess (``python -m hail_drivers.crazyflie.emulator
--count N``) serves N Crazyflies on consecutive loopback ports. A client opens one log block per
Crazyflie (stateEstimate.x/y/z/vx/vy/vz: 24 bytes, the most one packet holds of floats) at 20 Hz, then
at 100 Hz, and counts the data packets each Crazyflie sends over a window. Printed: the median and
minimum rate across Crazyflies against the nominal one, the emulator's CPU% (utime + stime from
/proc) and the client's own CPU% (to show the client is not the bottleneck).

Two clients:
- ``raw`` (every count): one thread and one socket per Crazyflie on a selector, speaking CRTP directly
  (log reset, create block v2, start; each request resent until answered). 50 cflib instances are too
  heavy for one client process on a small machine (cflib runs four threads per Crazyflie and decodes
  every packet in Python), so this is the figure for the emulator itself.
- ``cflib`` (1 and 10): the real cflib, one ``Crazyflie`` per vehicle in this process, connected in full
  (TOCs from a temporary cache) and its ``LogConfig`` started; samples counted in its callback.

The emulator's timers skip missed instants when it falls behind, so an overloaded emulator shows up as
lower rates, not as a backlog.

    python benchmarks/crazyflie_emulator_capacity.py [--quick]
"""

from __future__ import annotations

import logging
import os
import selectors
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _benchutil import flush, median, parse_args, print_header, stop_process

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
from px4_harness import free_port_range

LOOPBACK = "127.0.0.1"
CLK_TCK = os.sysconf("SC_CLK_TCK")
VARIABLES = ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.vx", "stateEstimate.vy",
             "stateEstimate.vz"]
OK_FRACTION = 0.95
LOG_PORT, SETTINGS, DATA = 5, 1, 2
CMD_CREATE_V2, CMD_START, CMD_RESET = 6, 3, 5


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def start_emulator(n: int, window_s: float) -> tuple[subprocess.Popen, int]:
    base = free_port_range(n)
    proc = subprocess.Popen([sys.executable, "-m", "hail_drivers.crazyflie.emulator", "--count", str(n),
                             "--base-port", str(base), "--duration", str(120 + 3 * window_s)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    for _ in range(n):  # one line per Crazyflie once bound
        if not proc.stdout.readline():
            raise RuntimeError(f"emulator for {n} Crazyflies did not start (exit status {proc.poll()})")
    return proc, base


def _header(port: int, channel: int) -> int:
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def _log_ids() -> list[int]:
    from hail_drivers.crazyflie.emulator.catalog import LOG_TOC
    return [LOG_TOC.index(v) for v in VARIABLES]


def _request(sock: socket.socket, payload: bytes, cmd: int) -> None:
    for _ in range(50):
        sock.send(bytes((_header(LOG_PORT, SETTINGS),)) + payload)
        sock.settimeout(0.1)
        try:
            while True:
                d = sock.recv(64)
                if d[0] >> 4 == LOG_PORT and d[0] & 3 == SETTINGS and d[1] == cmd:
                    return
        except TimeoutError:
            continue
    raise RuntimeError("no answer to a log setting")


def raw_rates(base: int, n: int, period_ms: int, warmup_s: float, window_s: float, pid: int) -> dict:
    ids = _log_ids()
    socks = []
    try:
        for i in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((LOOPBACK, 0))
            s.connect((LOOPBACK, base + i))
            socks.append(s)
            _request(s, bytes((CMD_RESET,)), CMD_RESET)
            _request(s, bytes((CMD_CREATE_V2, 1)) + b"".join(struct.pack("<BH", 7, x) for x in ids), CMD_CREATE_V2)
            _request(s, bytes((CMD_START, 1, period_ms // 10)), CMD_START)
        sel = selectors.DefaultSelector()
        for i, s in enumerate(socks):
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ, i)
        counts = [0] * n

        def drain(until: float) -> None:
            while (timeout := until - time.monotonic()) > 0:
                for key, _ in sel.select(timeout):
                    while True:
                        try:
                            d = key.fileobj.recv(64)
                        except BlockingIOError:
                            break
                        if d and d[0] >> 4 == LOG_PORT and d[0] & 3 == DATA:
                            counts[key.data] += 1

        drain(time.monotonic() + warmup_s)
        counts = [0] * n
        emu0, rx0, t0 = cpu_s(pid), time.process_time(), time.monotonic()
        drain(t0 + window_s)
        elapsed = time.monotonic() - t0
        emu_cpu, rx_cpu = cpu_s(pid) - emu0, time.process_time() - rx0
        sel.close()
    finally:
        for s in socks:
            s.close()
    return _result(counts, elapsed, emu_cpu, rx_cpu)


def cflib_rates(base: int, n: int, period_ms: int, warmup_s: float, window_s: float, pid: int) -> dict:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig

    cflib.crtp.init_drivers()
    cache = tempfile.mkdtemp(prefix="cf-bench-")
    cfs, counts, lock = [], [0] * n, threading.Lock()
    try:
        for i in range(n):
            cf = Crazyflie(rw_cache=cache)
            done = threading.Event()
            cf.fully_connected.add_callback(lambda uri, done=done: done.set())
            cf.open_link(f"udp://{LOOPBACK}:{base + i}")
            cfs.append(cf)
            if not done.wait(20):
                raise RuntimeError(f"cflib did not connect to Crazyflie {i}")
            conf = LogConfig(name="bench", period_in_ms=period_ms)
            for v in VARIABLES:
                conf.add_variable(v, "float")

            def count(ts, data, c, i=i):
                with lock:
                    counts[i] += 1

            conf.data_received_cb.add_callback(count)
            cf.log.add_config(conf)
            conf.start()
        time.sleep(warmup_s)
        with lock:
            counts[:] = [0] * n
        emu0, rx0, t0 = cpu_s(pid), time.process_time(), time.monotonic()
        time.sleep(window_s)
        with lock:
            got = list(counts)
        elapsed = time.monotonic() - t0
        emu_cpu, rx_cpu = cpu_s(pid) - emu0, time.process_time() - rx0
    finally:
        for cf in cfs:
            cf.close_link()
    return _result(got, elapsed, emu_cpu, rx_cpu)


def _result(counts: list[int], elapsed_s: float, emu_cpu_s: float, rx_cpu_s: float) -> dict:
    rates = [c / elapsed_s for c in counts]
    return {"median_hz": median(rates), "min_hz": min(rates), "total_s": sum(counts) / elapsed_s,
            "emu_cpu_pct": 100 * emu_cpu_s / elapsed_s, "rx_cpu_pct": 100 * rx_cpu_s / elapsed_s}


def _quiet_cflib_teardown() -> list[str]:
    """cflib's ping thread can race ``close_link`` (a send on the closed socket, then a join of itself):
    harmless here, counted instead of printed."""
    logging.getLogger("cflib").setLevel(logging.ERROR)
    seen: list[str] = []
    default = threading.excepthook

    def hook(args):
        if args.thread is not None and args.thread.name == "ping_thread":
            seen.append(repr(args.exc_value))
        else:
            default(args)

    threading.excepthook = hook
    return seen


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    teardown_errors = _quiet_cflib_teardown()
    counts = [1, 10, 50] if args.quick else [1, 10, 25, 50]
    cflib_counts = [1] if args.quick else [1, 10, 25, 50]
    warmup_s, window_s = (1.0, 2.0) if args.quick else (2.0, 5.0)
    print_header(f"Crazyflie emulator capacity: one emulator process, N Crazyflies, one 24-byte log block each; "
                 f"warm-up {warmup_s:g} s, window {window_s:g} s")
    print(f"{'client':>6} {'CFs':>4} {'nominal Hz':>10} {'median Hz':>9} {'min Hz':>7} {'packets/s':>9} "
          f"{'emulator CPU%':>13} {'client CPU%':>11}")
    for client, ns, fn in (("raw", counts, raw_rates), ("cflib", cflib_counts, cflib_rates)):
        for n in ns:
            for period_ms in (50, 10):
                proc, base = start_emulator(n, window_s)
                try:
                    r = fn(base, n, period_ms, warmup_s, window_s, proc.pid)
                finally:
                    stop_process(proc)
                nominal = 1000.0 / period_ms
                flag = "" if r["min_hz"] >= OK_FRACTION * nominal else "  < 95% of nominal"
                print(f"{client:>6} {n:>4} {nominal:>10.0f} {r['median_hz']:>9.2f} {r['min_hz']:>7.2f} "
                      f"{r['total_s']:>9.0f} {r['emu_cpu_pct']:>13.0f} {r['rx_cpu_pct']:>11.0f}{flag}")
                flush()
    if teardown_errors:
        print(f"\n(cflib's ping thread raised {len(teardown_errors)} time(s) while its links closed: "
              f"{teardown_errors[0]})")


if __name__ == "__main__":
    main()
