"""Running ``python -m hail_drivers.crazyflie.emulator`` in tests: the process, its ports, and small
cflib and raw-CRTP clients.

Ports are chosen free and below the ephemeral range (``px4_harness.free_port_range``): cflib's
UDP driver binds an ephemeral port of its own, which must not land on the emulator's. Every cflib
``Crazyflie`` made here points its TOC cache at a folder the test gives (its tmp_path).
"""

from __future__ import annotations

import socket
import threading
import time

from px4_harness import EmulatorProcess, free_port_range, udp_port_free

__all__ = ["CfClient", "Emulator", "RawLink", "free_port_range", "udp_port_free"]


class Emulator(EmulatorProcess):
    """A running emulator of ``count`` Crazyflies on ``base_port``..; stdout lines are collected by a thread.

    ``close()`` stops it with SIGINT and checks that it exited 0 and left its ports free.
    """

    def __init__(self, args: list[str] = (), count: int = 1, base_port: int | None = None):
        self.count = count
        self.base_port = free_port_range(count) if base_port is None else base_port
        super().__init__("hail_drivers.crazyflie.emulator",
                         ["--count", str(count), "--base-port", str(self.base_port), *args], "crazyflie ", count)

    def uri(self, i: int = 0) -> str:
        return f"udp://127.0.0.1:{self.base_port + i}"

    @property
    def ports(self) -> list[int]:
        return [self.base_port + i for i in range(self.count)]

    def close(self) -> None:
        rc = self.stop()
        assert rc == 0, f"emulator exited {rc}: {self._stderr}"
        busy = [p for p in self.ports if not udp_port_free(p)]
        assert not busy, f"ports still bound after exit: {busy}"

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            self.stop()


class RawLink:
    """A bare UDP CRTP client on 127.0.0.1 (no cflib), for counting what the emulator sends."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.connect(("127.0.0.1", port))

    def send(self, port: int, channel: int, data: bytes = b"") -> None:
        self.sock.send(bytes((((port & 0x0F) << 4) | 0x0C | (channel & 0x03),)) + bytes(data))

    def recv(self, timeout_s: float) -> tuple[int, int, bytes] | None:
        self.sock.settimeout(timeout_s)
        try:
            d = self.sock.recv(64)
        except (TimeoutError, ConnectionRefusedError):
            return None
        return d[0] >> 4, d[0] & 0x03, d[1:]

    def drain(self, timeout_s: float, until=None) -> list[tuple[int, int, bytes]]:
        """Every packet received until ``timeout_s`` of silence, or until ``until(packet)`` is true."""
        out = []
        while True:
            pk = self.recv(timeout_s)
            if pk is None:
                return out
            out.append(pk)
            if until is not None and until(pk):
                return out

    def request(self, port: int, channel: int, data: bytes, match, timeout_s: float = 0.2,
                attempts: int = 50) -> tuple[int, int, bytes] | None:
        """Send until a packet for which ``match(packet)`` is true arrives (a lossy link needs resends)."""
        for _ in range(attempts):
            self.send(port, channel, data)
            deadline = time.monotonic() + timeout_s
            while (left := deadline - time.monotonic()) > 0:
                pk = self.recv(left)
                if pk is not None and match(pk):
                    return pk
        return None

    def close(self) -> None:
        self.sock.close()


class CfClient:
    """A real cflib ``Crazyflie`` connected to ``uri`` with its TOC cache in ``cache_dir``, and the
    packets it sent (for checking what the connect asked for)."""

    def __init__(self, uri: str, cache_dir: str, timeout_s: float = 10.0):
        import cflib.crtp
        from cflib.crazyflie import Crazyflie

        cflib.crtp.init_drivers()
        self.cf = Crazyflie(rw_cache=str(cache_dir))
        self.sent = []
        self.cf.packet_sent.add_callback(lambda pk: self.sent.append((pk.port, pk.channel, bytes(pk.data))))
        done, failed = threading.Event(), []
        self.cf.fully_connected.add_callback(lambda u: done.set())
        self.cf.connection_failed.add_callback(lambda u, m: (failed.append(m), done.set()))
        started = time.monotonic()
        self.cf.open_link(uri)
        if not done.wait(timeout_s) or failed:
            self.close()
            raise AssertionError(f"cflib did not fully connect to {uri}: {failed or 'timeout'}")
        self.connect_s = time.monotonic() - started

    def log(self, names: list[str], period_ms: int):
        """Start a log block; returns the list its samples ``(timestamp_ms, {name: value})`` go to."""
        from cflib.crazyflie.log import LogConfig

        conf = LogConfig(name=f"b{len(self.cf.log.log_blocks)}", period_in_ms=period_ms)
        for n in names:
            conf.add_variable(n)
        samples: list = []
        conf.data_received_cb.add_callback(lambda ts, data, c: samples.append((ts, data)))
        self.cf.log.add_config(conf)
        conf.start()
        return samples

    def close(self) -> None:
        self.cf.close_link()
