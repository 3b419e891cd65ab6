"""Running ``python -m hail_drivers.mavsdk.emulator`` in tests: the process, free loopback ports, fast streams,
the profile."""

from __future__ import annotations

import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

ORIGIN = (47.397742, 8.545594, 488.0)
# status messages faster than PX4's defaults, so tests see mode changes sooner ('mavlink stream' in PX4 terms)
FAST = ("--stream", "HEARTBEAT=5", "--stream", "EXTENDED_SYS_STATE=5", "--stream", "SYS_STATUS=5",
        "--stream", "GPS_RAW_INT=5")


def profile(name: str) -> tuple[str, ...]:
    """The emulator's arguments for a profile: ``ideal`` (the default) or ``realistic`` (calibrated on PX4 SITL)."""
    return ("--profile", name)


def udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ephemeral_start() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def free_port_range(n: int) -> int:
    """A base port with n consecutive free UDP ports on 127.0.0.1, below the ephemeral range: the
    emulator and MAVSDK bind ephemeral ports of their own, which must not land on the ones chosen here."""
    top = _ephemeral_start() - n
    for _ in range(200):
        base = random.randint(20000, top)
        if all(udp_port_free(base + i) for i in range(n)):
            return base
    raise RuntimeError("no free UDP ports on 127.0.0.1")


class EmulatorProcess:
    """A running ``python -m MODULE ...`` emulator; its stdout lines are collected by a thread. It counts as
    started once ``count`` lines begin with ``ready_prefix`` (one per vehicle, as each socket is bound)."""

    def __init__(self, module: str, args: list[str], ready_prefix: str, count: int = 1):
        self.err = tempfile.TemporaryFile(mode="w+")
        self._stderr = ""
        self.started_s = time.monotonic()  # the emulator's clock starts a little later (its imports)
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args], stdout=subprocess.PIPE,
                                     stderr=self.err, text=True, bufsize=1)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + 10
        while sum(line.startswith(ready_prefix) for line in self.lines) < count:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise AssertionError(f"emulator did not start: {self.lines} {self.stderr}")
            time.sleep(0.01)

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def stderr(self) -> str:
        if self.err.closed:
            return self._stderr
        self.err.seek(0)
        return self.err.read()

    def stop(self, sig=signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._reader.join(5)
        self.proc.stdout.close()
        if not self.err.closed:
            self._stderr = self.stderr
            self.err.close()
        return self.proc.returncode


class Emulator(EmulatorProcess):
    """A running ``python -m hail_drivers.mavsdk.emulator`` process."""

    def __init__(self, args: list[str], count: int = 1):
        super().__init__("hail_drivers.mavsdk.emulator", args, "px4 sysid", count)
