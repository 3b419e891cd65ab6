"""cflib's threads and callbacks, bridged into asyncio.

cflib runs a receive thread per link and calls back from it (and from its own timers); its
calls take locks and may block (``close_link`` joins threads). So no cflib call runs on the
loop's thread: each runs on the vehicle's one worker thread, in order, bounded in time, and
every callback is posted to the loop with ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crtp.crtpstack import CRTPPort

from hail import clock
from hail.errors import LinkError

from . import link as resending
from .results import MIN_PROTOCOL_VERSION, connect_failure, wrong_protocol
from .uri import CrazyflieUri

log = logging.getLogger(__name__)
# cflib logs its warnings (a log packet for a block just deleted, a missing dongle) through logging: seen
# where the application configures logging, never printed by Python's last-resort handler mid-run.
logging.getLogger("cflib").addHandler(logging.NullHandler())

CLOSE_TIMEOUT_S = 5.0  # close_link joins cflib's threads (about 1 s each at worst)
MAGIC = b"Bitcraze Crazyflie"  # the link-source reply of every Crazyflie firmware
SUPERVISOR_ARM_REPLY = 0x81  # CMD_ARM_SYSTEM | reply bit: success, is armed


class _StagedCrazyflie(Crazyflie):
    """cflib's Crazyflie, telling which step of its connect sequence it has reached."""

    def __init__(self, *args, on_stage: Callable[[str], None], **kwargs):
        self._on_stage = on_stage
        super().__init__(*args, **kwargs)

    def _log_toc_updated_cb(self):
        self._on_stage("log_toc")
        super()._log_toc_updated_cb()

    def _mems_updated_cb(self):
        self._on_stage("memories")
        super()._mems_updated_cb()

    def _param_toc_updated_cb(self):
        self._on_stage("param_toc")
        super()._param_toc_updated_cb()


class CflibBridge:
    """One Crazyflie through cflib: open, calls on a worker thread, callbacks on the loop."""

    def __init__(self, uri: CrazyflieUri, cache_dir: str | None, resend: bool, call_timeout_s: float):
        self.uri = uri
        self.call_timeout_s = call_timeout_s
        resending.install()
        if uri.is_udp:
            resending.use_resending(uri.uri, resend)
        if cache_dir:
            os.makedirs(cache_dir, exist_ok=True)
        self._loop: asyncio.AbstractEventLoop | None = None
        self.stage = "requested"
        self.protocol_version: int | None = None
        self._opened: asyncio.Future | None = None
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"hail-cf {uri.uri}")
        self.cache_dir = cache_dir
        self.cf: Crazyflie | None = None  # made on the worker: it reads the TOC cache from disk
        self.on_lost: Callable[[str], None] | None = None  # called on the loop when cflib loses the link
        self.on_arm_reply: Callable[[bool, bool], None] | None = None  # success, is armed
        self.on_hl_answer: Callable[[int, int], None] | None = None  # command byte, result
        self._open = False

    # -- thread -> loop ---------------------------------------------------------
    def _post(self, fn: Callable, *args) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:
            pass  # the loop closed meanwhile

    def _stage_from_thread(self, stage: str) -> None:
        self._post(self._set_stage, stage)

    def _set_stage(self, stage: str) -> None:
        self.stage = stage

    def _fail(self, error: Exception) -> None:
        if self._opened is not None and not self._opened.done():
            self._opened.set_exception(error)

    def _succeed(self) -> None:
        self.stage = "done"
        if self._opened is not None and not self._opened.done():
            self._opened.set_result(None)

    # cflib callbacks (its threads)
    def _on_link_source(self, pk) -> None:
        if pk.channel != resending.LINK_SOURCE:
            return
        if bytes(pk.data[:len(MAGIC)]) == MAGIC:
            self._post(self._set_stage, "answered")
        else:
            self._post(self._fail, wrong_protocol(self.uri.uri, -1))

    def _on_platform(self, pk) -> None:
        if pk.channel == resending.PLATFORM_VERSION and len(pk.data) >= 2 and pk.data[0] == 0:
            self._post(self._got_version, int(pk.data[1]))

    def _got_version(self, version: int) -> None:
        self.protocol_version = version
        if version < MIN_PROTOCOL_VERSION:
            self._fail(wrong_protocol(self.uri.uri, version))
        elif self.stage in ("requested", "answered"):
            self.stage = "version"

    def _on_supervisor(self, pk) -> None:
        data = bytes(pk.data)
        if len(data) >= 3 and data[0] == SUPERVISOR_ARM_REPLY and self.on_arm_reply is not None:
            self._post(self.on_arm_reply, bool(data[1]), bool(data[2]))

    def _on_high_level(self, pk) -> None:
        data = bytes(pk.data)
        if len(data) >= 4 and self.on_hl_answer is not None:
            self._post(self.on_hl_answer, data[0], data[3])

    def _on_fully_connected(self, uri) -> None:
        self._post(self._succeed)

    def _on_connection_failed(self, uri, message) -> None:
        self._post(self._fail, LinkError(f"{uri}: connection failed: {str(message).splitlines()[0]}"))

    def _on_connection_lost(self, uri, message) -> None:
        if self.on_lost is not None:
            self._post(self.on_lost, str(message).splitlines()[0] if message else "connection lost")

    # -- calls --------------------------------------------------------------------
    async def call(self, fn: Callable, *args, what: str = "cflib call", timeout_s: float | None = None) -> Any:
        """``fn(*args)`` on the worker thread; ``LinkError`` if it takes longer than the timeout
        (the call finishes on its thread, and the next waits behind it)."""
        loop = asyncio.get_running_loop()
        try:
            future = loop.run_in_executor(self._worker, fn, *args)
        except RuntimeError as exc:  # the worker was shut down: closed
            raise LinkError(f"{self.uri.uri}: {what}: link closed") from exc
        timeout_s = self.call_timeout_s if timeout_s is None else timeout_s
        try:
            return await clock.wait_for(future, timeout_s)
        except asyncio.TimeoutError:
            raise LinkError(f"{self.uri.uri}: {what}: no return within {timeout_s:g} s") from None

    def submit(self, fn: Callable, *args):
        """``fn(*args)`` on the worker thread, not awaited (setpoints, external positions); its
        ``concurrent.futures.Future``, or None once closed."""
        try:
            future = self._worker.submit(fn, *args)
        except RuntimeError:
            return None  # closed
        future.add_done_callback(_log_failure)
        return future

    async def open(self, timeout_s: float, connect_timeout_s: float | None = None) -> None:
        """Connect and wait for cflib's ``fully_connected`` (TOCs and parameter values in); ``LinkError``
        naming the URI and the missing step after ``timeout_s`` (what is left of ``connect_timeout_s``)."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._opened = loop.create_future()
        deadline_s = loop.time() + timeout_s
        self.cf = cf = await self.call(lambda: _StagedCrazyflie(rw_cache=self.cache_dir,
                                                                 on_stage=self._stage_from_thread),
                                       what="cflib setup", timeout_s=timeout_s)
        cf.add_port_callback(CRTPPort.LINKCTRL, self._on_link_source)
        cf.add_port_callback(CRTPPort.PLATFORM, self._on_platform)
        cf.add_port_callback(CRTPPort.SUPERVISOR, self._on_supervisor)
        cf.add_port_callback(CRTPPort.SETPOINT_HL, self._on_high_level)
        cf.fully_connected.add_callback(self._on_fully_connected)
        cf.connection_failed.add_callback(self._on_connection_failed)
        cf.connection_lost.add_callback(self._on_connection_lost)
        self._open = True
        await self.call(cf.open_link, self.uri.uri, what="open link", timeout_s=max(0.1, deadline_s - loop.time()))
        try:
            await clock.wait_for(asyncio.shield(self._opened), max(0.0, deadline_s - loop.time()))
        except asyncio.TimeoutError:
            error = connect_failure(self.uri.uri, connect_timeout_s or timeout_s, self.stage, self.protocol_version)
            link = self.link_stats()
            if self.stage == "requested" and link is not None and link.refused:
                error = LinkError(f"{error} (port unreachable: nothing listens on it)")
            raise error from None

    async def add_log_block(self, name: str, period_ms: int, variables: list[tuple[str, str]],
                            on_data: Callable[[str, int, dict], None],
                            on_error: Callable[[str, str], None]) -> LogConfig:
        """A started log block; ``on_data(name, timestamp_ms, values)`` on the loop for each packet."""
        block = LogConfig(name=name, period_in_ms=period_ms)
        for var, ctype in variables:
            block.add_variable(var, ctype)
        block.data_received_cb.add_callback(lambda ts, data, conf: self._post(on_data, name, ts, data))
        block.error_cb.add_callback(lambda conf, msg: self._post(on_error, name, str(msg)))

        def add_and_start():
            self.cf.log.add_config(block)
            block.start()

        await self.call(add_and_start, what=f"log block {name}")
        return block

    def _detach_link(self) -> None:
        link, self.cf.link = self.cf.link, None  # on the worker: cflib reads it there
        if link is not None:
            link.close()

    def link_stats(self) -> Any:
        """The resending link's counters, if that link carries this Crazyflie."""
        link = self.cf.link if self.cf is not None else None
        return link if isinstance(link, resending.ResendingUdpLink) else None

    async def close(self, keep_motors: bool = False) -> None:
        """Close the link. cflib's ``close_link`` first sends a zero-thrust setpoint, which stops the
        motors of a flying Crazyflie; ``keep_motors`` closes the link under cflib before that, so the
        firmware goes on with what it was doing (a landing, a hover)."""
        if self._open:
            self._open = False
            try:
                if self.cf.link is not None and self.stage == "done":
                    # the firmware streams its log blocks until told otherwise, into the next connect
                    await self.call(self.cf.log.reset, what="log reset", timeout_s=CLOSE_TIMEOUT_S)
                if keep_motors:
                    await self.call(self._detach_link, what="close link", timeout_s=CLOSE_TIMEOUT_S)
                await self.call(self.cf.close_link, what="close link", timeout_s=CLOSE_TIMEOUT_S)
            except LinkError as exc:
                log.warning("%s", exc)
        self._worker.shutdown(wait=False)
        self._loop = None


def _log_failure(future) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.debug("cflib call failed: %r", future.exception())
