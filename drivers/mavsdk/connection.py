"""One MAVSDK instance per connection URL, shared by the vehicles of a run that use it.

Several PX4s behind one URL (a telemetry-radio mesh, a multi-vehicle SITL port) are told
apart by MAVLink system id; each system may be claimed by one vehicle only, so messages
of one vehicle are never taken for another's.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import socket
import re
from concurrent.futures import ThreadPoolExecutor

from hail import clock
from hail.errors import ConfigError, LinkError

from .results import bounded

SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial")
_HOST_PORT = re.compile(r"^(\[[0-9a-fA-F:]+\]|[^:/\s]+):(\d{1,5})$")
_SERIAL = re.compile(r"^(/[^:\s]+)(:(\d+))?$")
_FORMS = "udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT or serial:///dev/ttyX:BAUD"

# MAVSDK runs every call in the loop's default executor; a call that never returns keeps its
# thread, so the pool must be larger than asyncio's default (cpu count + 4).
EXECUTOR_THREADS = 64
_EXECUTOR_ATTR = "_hail_mavsdk_executor"
_log_routed = False


def parse_url(address: str | None) -> str:
    """A MAVSDK connection URL, checked; ``ConfigError`` names the forms accepted."""
    if not address:
        raise ConfigError("address", "a MAVSDK driver needs an address", address, _FORMS)
    scheme, sep, rest = address.partition("://")
    if not sep or scheme not in SCHEMES:
        raise ConfigError("address", f"unknown connection '{address}'", address, _FORMS)
    if scheme == "serial":
        m = _SERIAL.match(rest)
        ok = m is not None and (m.group(3) is None or int(m.group(3)) > 0)
    else:
        m = _HOST_PORT.match(rest)
        ok = m is not None and 0 < int(m.group(2)) <= 65535
    if not ok:
        raise ConfigError("address", f"malformed connection '{address}'", address, _FORMS)
    return address


def check_udpin_free(url: str) -> None:
    """Refuse a ``udpin://HOST:PORT`` that another process already holds: MAVSDK binds it with
    address reuse, and two processes on one port would silently share (and steal) its vehicles.
    A plain bind, without SO_REUSEADDR/SO_REUSEPORT, fails while anyone else holds the port."""
    if not url.startswith("udpin://"):
        return
    host, _, port = url[len("udpin://"):].rpartition(":")
    try:
        port_number = int(port)
    except ValueError:
        return  # MAVSDK reports a malformed URL itself
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", port_number))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(f"{url}: UDP port {port_number} is already in use by another process "
                            "(another hail run or ground station on the same port?)") from None
    finally:
        probe.close()


def route_mavsdk_log() -> None:
    """MAVSDK's own log lines into Python logging (logger ``mavsdk``), never to stdout or stderr."""
    global _log_routed
    if _log_routed:
        return
    from mavsdk.logging import log_subscribe

    logger = logging.getLogger("mavsdk")
    # Seen only where the application configures logging: without a handler of its own, Python's
    # last-resort handler would print MAVSDK's warnings ("Timeout for not-existing command") to stderr.
    logger.addHandler(logging.NullHandler())
    levels = (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR)

    def forward(level, message: str, file: str | None, line: int) -> bool:
        logger.log(levels[min(int(level), 3)], "%s", message)
        return True  # handled: MAVSDK prints nothing

    log_subscribe(forward)
    _log_routed = True


# MAVSDK's destructors join its own threads, which may wait on a call still running: never on the loop's
# thread, and never longer than this.
DESTROY_TIMEOUT_S = 10.0


async def destroy_off_loop(what, name: str) -> None:
    """``what.destroy()`` in an executor thread, bounded: a destructor that blocks must not freeze the loop
    (the run's other vehicles, its log, its stop). One that never returns is left behind, logged."""
    future = asyncio.get_running_loop().run_in_executor(None, what.destroy)
    done, _ = await asyncio.wait({future}, timeout=DESTROY_TIMEOUT_S)
    if not done:
        logging.getLogger(__name__).warning("MAVSDK %s did not finish destroying within %g s; left behind",
                                            name, DESTROY_TIMEOUT_S)
    elif future.exception() is not None:
        logging.getLogger(__name__).warning("MAVSDK %s: destroy failed: %s", name, future.exception())


def ensure_executor(loop: asyncio.AbstractEventLoop) -> None:
    if getattr(loop, _EXECUTOR_ATTR, None) is None:
        pool = ThreadPoolExecutor(max_workers=EXECUTOR_THREADS, thread_name_prefix="hail-mavsdk")
        loop.set_default_executor(pool)
        setattr(loop, _EXECUTOR_ATTR, pool)


class Connection:
    """A ``mavsdk.asyncio.Mavsdk`` listening on one URL, and which vehicle owns which system."""

    def __init__(self, url: str, forward_url: str | None = None):
        self.url = url
        self.forward_url = forward_url  # a ground station's link: MAVSDK relays both ways
        self._sdk = None
        self._opening: asyncio.Task | None = None
        self._owners: dict[int, str] = {}  # system id -> vehicle id

    async def open(self, timeout_s: float) -> None:
        if self._opening is None:  # the first vehicle opens it; the others wait for the same task
            self._opening = asyncio.ensure_future(self._open())
        opening = self._opening
        try:
            await clock.wait_for(asyncio.shield(opening), timeout_s)
        except asyncio.TimeoutError:
            raise LinkError(f"{self.url}: MAVSDK did not open the connection within {timeout_s:g} s") from None
        except LinkError:
            if self._opening is opening:  # a later connect tries afresh
                self._opening = None
            raise

    async def _open(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.enums import ForwardingOption

        ensure_executor(asyncio.get_running_loop())
        route_mavsdk_log()
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        forwarding = ForwardingOption.ON if self.forward_url else ForwardingOption.OFF
        for url in filter(None, (self.url, self.forward_url)):
            try:
                check_udpin_free(url)
            except LinkError:
                await destroy_off_loop(sdk, f"instance on {url}")
                raise
            try:
                await sdk.add_any_connection(url, forwarding)
            except Exception as exc:  # MavsdkConnectionError: port in use, no such device, bad URL
                await destroy_off_loop(sdk, f"instance on {url}")
                raise LinkError(f"{url}: cannot open: {exc}") from exc
        self._sdk = sdk

    async def system(self, vehicle_id: str, system_id: int | None, timeout_s: float):
        """The autopilot with ``system_id`` (any autopilot if None), claimed for ``vehicle_id``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        seen: set[int] = set()
        while True:
            for system in await bounded(self._sdk.get_systems(), max(0.1, deadline - loop.time()), "connect"):
                sysid = await system.get_system_id()
                if not await system.has_autopilot():
                    continue
                seen.add(sysid)
                if (system_id is None or sysid == system_id) and self._owners.get(sysid) in (None, vehicle_id):
                    self._owners[sysid] = vehicle_id
                    return system, sysid
            if loop.time() >= deadline:
                break
            await asyncio.sleep(0.1)
        wanted = f"system id {system_id}" if system_id is not None else "an autopilot"
        if seen:
            taken = ", ".join(f"{s} ({self._owners[s]})" if s in self._owners else str(s) for s in sorted(seen))
            raise LinkError(f"{vehicle_id}: {self.url}: no free {wanted} within {timeout_s:.1f} s "
                            f"(heard system ids: {taken})")
        raise LinkError(f"{vehicle_id}: no autopilot heartbeat on {self.url} within {timeout_s:.1f} s")

    def release(self, system_id: int | None) -> None:
        self._owners.pop(system_id, None)

    @property
    def in_use(self) -> bool:
        return bool(self._owners)

    async def aclose(self) -> None:
        """Destroy the MAVSDK instance; a later ``open`` starts a new one."""
        opening, self._opening = self._opening, None
        if opening is not None and not opening.done():
            opening.cancel()
        sdk, self._sdk = self._sdk, None
        if sdk is not None:
            await destroy_off_loop(sdk, f"instance on {self.url}")
        self._owners.clear()
