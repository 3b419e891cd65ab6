"""A UDP CRTP link that resends the requests left unanswered, registered with cflib for ``udp://``.

cflib resends a request only when its link says ``needs_resending`` (the Crazyradio without
safelink), and its UDP driver does not: one lost reply to a TOC, parameter or log-control request
then stalls a connect for good, and the version queries that open a connect are never resent at
all. This link keeps every request that expects an answer until the answer comes (matched the way
the firmware answers: same port and channel, the request's leading bytes echoed), and sends it
again after a timeout that follows the measured round trip. Replies to a duplicate are harmless:
cflib drops TOC items it did not ask for and takes a second "block exists" as success.

One datagram is one CRTP packet (header byte, then up to 30 data bytes), as cflib's UdpDriver and
the firmware's SITL speak it.
"""

from __future__ import annotations

import errno
import logging
import queue
import socket
import threading
import time
import weakref
from dataclasses import dataclass
from urllib.parse import urlparse

from cflib.crtp.crtpdriver import CRTPDriver
from cflib.crtp.crtpstack import CRTPPacket
from cflib.crtp.exceptions import WrongUriType

log = logging.getLogger(__name__)

# CRTP ports and channels whose requests the firmware answers (crtp.h, log.c, param.c, mem.c,
# platformservice.c, supervisor.c)
PARAM, MEM, LOGGING, SUPERVISOR, PLATFORM, LINKCTRL = 0x02, 0x04, 0x05, 0x09, 0x0D, 0x0F
TOC_CHANNEL, LOG_CONTROL_CHANNEL = 0, 1
PARAM_READ, PARAM_WRITE, PARAM_MISC = 1, 2, 3
MEM_INFO, MEM_READ, MEM_WRITE = 0, 1, 2
LINK_SOURCE = 1  # link service: "Bitcraze Crazyflie" back, the start of every connect
PLATFORM_VERSION = 1
CMD_TOC_ELEMENT, CMD_TOC_ITEM_V2 = 0, 2
CMD_RESET_LOGGING = 5
SUPERVISOR_REPLY_BIT = 0x80

INITIAL_RTO_S = 0.2  # before a round trip was measured (cflib's own resend timeout)
MIN_RTO_S = 0.03
MAX_RTO_S = 1.0
MAX_TRIES = 20  # a request the firmware never answers (an unknown command) is not sent for ever
RECV_SLICE_S = 0.05  # the receive thread wakes at least this often (resends, close)


def reply_prefix(port: int, channel: int, data: bytes) -> bytes | None:
    """The leading data bytes of the firmware's answer to this request, or None when the packet
    is not a request (setpoints, high-level commands, external positions: streams, never resent)."""
    if port == LINKCTRL and channel == LINK_SOURCE:
        return b""
    if not data:
        return None
    cmd = data[0]
    if port == PLATFORM and channel == PLATFORM_VERSION:
        return data[:1]
    if port in (LOGGING, PARAM) and channel == TOC_CHANNEL:
        if cmd == CMD_TOC_ITEM_V2:
            return data[:3]
        return data[:2] if cmd == CMD_TOC_ELEMENT else data[:1]
    if port == LOGGING and channel == LOG_CONTROL_CHANNEL:
        return data[:1] if cmd == CMD_RESET_LOGGING else data[:2]
    if port == PARAM and channel in (PARAM_READ, PARAM_WRITE):
        return data[:2]
    if port == PARAM and channel == PARAM_MISC:
        return data[:3]
    if port == MEM and channel == MEM_INFO:
        return data[:1] if cmd in (0, 1) else data[:2]
    if port == MEM and channel in (MEM_READ, MEM_WRITE):
        return data[:5]
    if port == SUPERVISOR:
        return bytes([cmd | SUPERVISOR_REPLY_BIT])
    return None


@dataclass
class _Pending:
    raw: bytes
    sent_s: float
    due_s: float
    tries: int = 1


class RoundTrip:
    """The smoothed round trip and the resend timeout it gives (RFC 6298's estimator)."""

    def __init__(self) -> None:
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0

    def add(self, rtt_s: float) -> None:
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2
        else:
            self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt_s)
            self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt_s

    def timeout_s(self, tries: int = 1) -> float:
        base = INITIAL_RTO_S if self.srtt_s is None else self.srtt_s + 4 * self.rttvar_s
        return min(MAX_RTO_S, max(MIN_RTO_S, base) * (1.5 ** (tries - 1)))


class ResendingUdpLink(CRTPDriver):
    """cflib link driver for ``udp://HOST:PORT`` that resends unanswered requests."""

    #: the ``udp://`` URIs this link carries (``use_resending``); any other is left to cflib's UdpDriver,
    #: so that registering it changes nothing for cflib users in the same process
    uris: set[str] = set()
    #: every link open now (tests and benchmarks read their counters)
    instances: "weakref.WeakSet[ResendingUdpLink]" = weakref.WeakSet()

    def __init__(self):
        super().__init__()
        self.needs_resending = False  # this link resends itself; cflib's timers would duplicate it
        self.uri = ""
        self._socket: socket.socket | None = None
        self._in: queue.Queue = queue.Queue()
        self._pending: dict[tuple[int, int, bytes], _Pending] = {}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error_cb = None
        self.rtt = RoundTrip()
        self.sent = self.received = self.resent = self.given_up = 0
        self.refused = False  # nothing listened on the port at least once (ICMP port unreachable)

    # -- cflib's driver interface ------------------------------------------------
    def connect(self, uri, radio_link_statistics_callback, link_error_callback):
        if not uri.startswith("udp://") or uri not in self.uris:
            raise WrongUriType("not a udp:// URI of the resending link")
        if self._socket is not None:
            raise Exception("link already open")
        parsed = urlparse(uri)
        self.uri = uri
        self._error_cb = link_error_callback
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect((parsed.hostname, parsed.port))
        sock.settimeout(RECV_SLICE_S)
        self._socket = sock
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"hail-cf-link {uri}", daemon=True)
        self._thread.start()
        self.instances.add(self)

    def send_packet(self, pk):
        sock = self._socket
        if sock is None:
            return
        data = bytes(pk.data)
        raw = bytes([pk.header]) + data
        port, channel = (pk.header >> 4) & 0x0F, pk.header & 0x03
        prefix = reply_prefix(port, channel, data)
        if prefix is not None:
            now_s = time.monotonic()
            with self._lock:
                self._pending[(port, channel, prefix)] = _Pending(raw, now_s, now_s + self.rtt.timeout_s())
        self._send(raw)

    def receive_packet(self, wait=0):
        if self._stop.is_set():
            return None  # closed: cflib's receiving thread must not wait here for its stop
        try:
            if wait == 0:
                return self._in.get(False)
            return self._in.get(True, None if wait < 0 else wait)
        except queue.Empty:
            return None

    def get_status(self):
        return f"resending UDP link: {self.sent} sent, {self.resent} resent, {self.received} received"

    def get_name(self):
        return "udp"

    def scan_interface(self, address=None):
        return []  # scanning sends to ports nobody named; udp:// URIs are given, not found

    def close(self):
        self._stop.set()
        self._in.put(None)  # wakes cflib's receiving thread out of its one-second wait
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(2 * RECV_SLICE_S + 1.0)
        sock, self._socket = self._socket, None
        if sock is not None:
            sock.close()
        with self._lock:
            self._pending.clear()
        self._error_cb = None
        self.instances.discard(self)

    # -- internals ---------------------------------------------------------------
    @property
    def pending_count(self) -> int:
        with self._lock:
            return len(self._pending)

    def _send(self, raw: bytes) -> None:
        sock = self._socket
        if sock is None:
            return
        try:
            sock.send(raw)
            self.sent += 1
        except ConnectionRefusedError:
            self.refused = True  # a reply to an earlier datagram was "port unreachable"; keep trying
        except OSError as exc:
            if self._error_cb is not None and not self._stop.is_set():
                self._error_cb(f"ResendingUdpLink: cannot send to {self.uri}: {exc}")

    def _run(self) -> None:
        sock = self._socket
        while not self._stop.is_set():
            try:
                raw = sock.recv(64)
            except socket.timeout:
                raw = None
            except ConnectionRefusedError:
                self.refused = True
                raw = None
            except OSError as exc:
                if self._stop.is_set():
                    break
                if exc.errno in (errno.EBADF, errno.ENOTSOCK):
                    break
                log.warning("%s: receive failed: %s", self.uri, exc)
                raw = None
            if raw:
                self.received += 1
                self._answered(raw)
                self._in.put(CRTPPacket(raw[0], raw[1:]))
            self._resend_due()

    def _answered(self, raw: bytes) -> None:
        port, channel, data = (raw[0] >> 4) & 0x0F, raw[0] & 0x03, raw[1:]
        with self._lock:
            best = None
            for key in self._pending:
                if key[0] == port and key[1] == channel and data.startswith(key[2]) \
                        and (best is None or len(key[2]) > len(best[2])):
                    best = key
            if best is None:
                return
            pending = self._pending.pop(best)
        if pending.tries == 1:  # Karn: a resent request's answer says nothing of the round trip
            self.rtt.add(time.monotonic() - pending.sent_s)

    def _resend_due(self) -> None:
        now_s = time.monotonic()
        due = []
        with self._lock:
            for key, pending in list(self._pending.items()):
                if pending.due_s > now_s:
                    continue
                if pending.tries >= MAX_TRIES:
                    del self._pending[key]
                    self.given_up += 1
                    log.info("%s: no answer to %s after %d tries", self.uri, pending.raw.hex(), pending.tries)
                    continue
                pending.tries += 1
                pending.due_s = now_s + self.rtt.timeout_s(pending.tries)
                due.append(pending.raw)
        for raw in due:
            self.resent += 1
            self._send(raw)


_install_lock = threading.Lock()


def install() -> None:
    """Make cflib's drivers ready, with this link first in line for the ``udp://`` URIs it carries."""
    import cflib.crtp

    with _install_lock:
        if not cflib.crtp.CLASSES:
            cflib.crtp.init_drivers()
        if ResendingUdpLink not in cflib.crtp.CLASSES:
            cflib.crtp.CLASSES.insert(0, ResendingUdpLink)


def use_resending(uri: str, resend: bool = True) -> None:
    """``resend``: cflib opens ``uri`` (a ``udp://`` URI) with this link; else with its own UdpDriver."""
    install()
    if resend:
        ResendingUdpLink.uris.add(uri)
    else:
        ResendingUdpLink.uris.discard(uri)
