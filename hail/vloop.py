"""A virtual-time asyncio event loop.

Its clock does not follow the wall: whenever no callback is ready, it jumps
straight to the next scheduled timer. A 900 s experiment therefore takes as long
as its callbacks take to run. When nothing is ready and no timer is scheduled,
the run can never progress; the loop raises ``DeadlockError`` instead of hanging
(after a short real-time grace, so a thread finishing an executor job or a
signal can still wake it).

The opposite failure, a livelock, is reported too: callbacks that keep running
for ``livelock_after_s`` of wall time (default 20 s) while the virtual clock
never advances raise ``LivelockError``. A coroutine that never yields at all
(one callback that never returns) is interrupted inside that callback by a
watchdog thread, and a SIGINT/SIGTERM arriving while one callback has run for
over a second interrupts it the same way, so such a run still stops on a signal.

With ``rate`` set (a run a person watches, ``hail run --gui``) the loop is paced to the wall
clock: virtual time never runs ahead of ``rate`` times the wall time, and the wait for the next
timer is a real wait on the sockets (a web server on the loop answers during it). A run that
falls behind is re-anchored rather than let race to catch up.
"""

from __future__ import annotations

import asyncio
import ctypes
import math
import selectors
import signal
import threading
import time

from .errors import DeadlockError, LivelockError

# The virtual loop running in each thread, by thread id: ``hail.clock.now()`` reads it without
# ``asyncio.get_running_loop()`` (on 3.11 a getpid system call; a run reads the clock ~30 times a leg).
running_loops: dict[int, "VirtualTimeLoop"] = {}

_POLL_EVERY = 64  # busy iterations between real polls of the file descriptors
LIVELOCK_AFTER_S = 20.0  # wall seconds without the virtual clock advancing: far beyond any sane callback burst
_SIGNAL_BUSY_S = 1.0  # a signal arriving while one callback has run this long interrupts that callback
_PACED_WAIT_S = 0.1  # paced: one real wait at most this long, so the watchdogs see the clock move
_PACED_MAX_LAG_S = 0.5  # paced: wall seconds behind schedule after which the pace is re-anchored


class _Pacer:
    """Virtual time at ``rate`` x wall time from an anchor (wall, virtual)."""

    def __init__(self, rate: float):
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"rate must be a positive finite number, not {rate!r}")
        self.rate = rate
        self._anchor: tuple[float, float] | None = None  # (wall_s, virtual_s)

    def wait(self, loop: "VirtualTimeLoop", real: selectors.BaseSelector, timeout_s: float):
        """Wait (really) towards the timer ``timeout_s`` virtual seconds ahead; advance the clock
        by what the wall allowed."""
        now_v, wall = loop._virtual_now_s, time.monotonic()
        if self._anchor is None or (wall - self._anchor[0]) * self.rate + self._anchor[1] - now_v \
                > _PACED_MAX_LAG_S * self.rate:
            self._anchor = (wall, now_v)
        wall0, v0 = self._anchor
        target_v = now_v + timeout_s
        wait_s = min(wall0 + (target_v - v0) / self.rate - wall, _PACED_WAIT_S)
        events = real.select(max(0.0, wait_s))
        allowed_v = v0 + (time.monotonic() - wall0) * self.rate
        if allowed_v >= target_v:
            loop._advance(timeout_s)  # lands exactly on the timer's deadline
        elif allowed_v > now_v:
            loop._advance(allowed_v - now_v)
        else:
            loop._progress_wall_s = time.monotonic()
        return events


class _VirtualSelector(selectors.BaseSelector):
    """Wraps the real selector; turns waiting into advancing the loop's clock."""

    def __init__(self, loop_ref: "VirtualTimeLoop", deadlock_grace_s: float):
        self._real = selectors.DefaultSelector()
        self._zero_polls = 0
        self._loop = loop_ref
        self._grace_s = deadlock_grace_s

    def register(self, fileobj, events, data=None):
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def get_map(self):
        return self._real.get_map()

    def close(self):
        self._real.close()

    def select(self, timeout=None):
        if timeout is None:
            # Nothing ready, no timer: only another thread or a signal can help.
            events = self._real.select(self._grace_s)
            self._loop._progress_wall_s = time.monotonic()
            if not events:
                raise DeadlockError(
                    f"virtual-time run deadlocked at t={self._loop.time():.3f} s: "
                    "no callback is ready and no timer is scheduled"
                )
            return events
        if timeout > 0:
            if self._loop.pacer is not None:
                return self._loop.pacer.wait(self._loop, self._real, timeout)
            self._loop._advance(timeout)
            return self._real.select(0)
        self._loop._unstick()
        # Callbacks are ready: poll the real selector (signals, other threads) only now and
        # then; this path runs once per loop iteration.
        self._zero_polls += 1
        if self._zero_polls >= _POLL_EVERY:
            self._zero_polls = 0
            self._loop._check_livelock()
            return self._real.select(0)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """``asyncio.SelectorEventLoop`` whose ``time()`` is virtual and starts at 0."""

    _hail_epoch_s = 0.0  # hail.clock's epoch (set_epoch overrides it per loop)

    def __init__(self, deadlock_grace_s: float = 0.25, livelock_after_s: float | None = None,
                 rate: float | None = None):
        self._virtual_now_s = 0.0
        self.pacer: _Pacer | None = None  # None: as fast as the callbacks run
        self.livelock_after_s = LIVELOCK_AFTER_S if livelock_after_s is None else livelock_after_s
        self._progress_wall_s = time.monotonic()  # last clock advance (or wait for real events)
        self._step_wall_s = self._progress_wall_s  # start of the current loop iteration
        self._loop_thread_id: int | None = None
        super().__init__(selector=_VirtualSelector(self, deadlock_grace_s))
        self.virtual = True
        if rate is not None:
            try:
                self.pacer = _Pacer(rate)
            except ValueError:
                self.close()
                raise

    # -- livelock -----------------------------------------------------------------------

    def _livelock_error(self, why: str) -> LivelockError:
        return LivelockError(f"virtual-time run livelocked at t={self._virtual_now_s:.3f} s: {why}")

    def _check_livelock(self) -> None:
        stalled_s = time.monotonic() - self._progress_wall_s
        if stalled_s > self.livelock_after_s:
            raise self._livelock_error(f"callbacks ran for {stalled_s:.1f} s of wall time "
                                       "without the clock advancing")

    def _run_once(self):
        self._step_wall_s = time.monotonic()
        super()._run_once()

    def run_forever(self):
        self._loop_thread_id = thread_id = threading.get_ident()
        self._progress_wall_s = self._step_wall_s = time.monotonic()
        done = threading.Event()
        watchdog = threading.Thread(target=self._watch, args=(done,), name="hail-vloop-watchdog", daemon=True)
        watchdog.start()
        outer = running_loops.get(thread_id)
        running_loops[thread_id] = self
        try:
            super().run_forever()
        finally:
            if outer is None:
                running_loops.pop(thread_id, None)
            else:
                running_loops[thread_id] = outer
            done.set()
            watchdog.join()

    def _watch(self, done: threading.Event) -> None:
        """One callback that never returns cannot be seen from inside the loop: raise
        ``LivelockError`` inside it from here (the next loop iteration resets the stall)."""
        period_s = min(1.0, self.livelock_after_s / 4)
        while not done.wait(period_s):
            if time.monotonic() - self._step_wall_s > self.livelock_after_s:
                self._step_wall_s = time.monotonic()
                self._interrupt_callback()

    def _interrupt_callback(self) -> None:
        message = str(self._livelock_error(f"a callback ran over {self.livelock_after_s:g} s without yielding"))
        # The interpreter raises a class with no arguments: give it its message this way.
        error_class = type("LivelockError", (LivelockError,), {"__init__": lambda e: LivelockError.__init__(e, message)})
        ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._loop_thread_id),
                                                   ctypes.py_object(error_class))

    def add_signal_handler(self, sig, callback, *args):
        super().add_signal_handler(sig, callback, *args)
        # asyncio's own Python-level handler does nothing (the wakeup fd carries the signal to the
        # next iteration); this one also breaks a callback that would never let that iteration come.
        signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        busy_s = time.monotonic() - self._step_wall_s
        if busy_s > _SIGNAL_BUSY_S:
            self._step_wall_s = time.monotonic()
            raise self._livelock_error(f"a callback ran {busy_s:.1f} s without yielding; "
                                       f"interrupted by {signal.Signals(signum).name}")

    def time(self) -> float:
        return self._virtual_now_s

    def _advance(self, dt_s: float) -> None:
        target_s = self._virtual_now_s + dt_s
        # Land exactly on the next timer's deadline so repeated sleeps do not drift.
        scheduled = self._scheduled
        if scheduled and abs(scheduled[0]._when - target_s) < 1e-6:
            target_s = max(target_s, scheduled[0]._when)
        self._virtual_now_s = target_s
        self._progress_wall_s = time.monotonic()
        self._unstick()

    def _unstick(self) -> None:
        """asyncio runs a timer once ``when < time() + clock resolution``. Past ~2**24 s that sum rounds
        back to ``time()``, and a timer due exactly now would never run (a livelock): step one
        representable value past it."""
        scheduled = self._scheduled
        now_s = self._virtual_now_s
        if scheduled and scheduled[0]._when <= now_s and now_s + self._clock_resolution <= scheduled[0]._when:
            self._virtual_now_s = math.nextafter(now_s, math.inf)


def new_virtual_loop(deadlock_grace_s: float = 0.25, livelock_after_s: float | None = None,
                     rate: float | None = None) -> VirtualTimeLoop:
    return VirtualTimeLoop(deadlock_grace_s, livelock_after_s, rate)


def run_virtual(coro, *, deadlock_grace_s: float = 0.25, livelock_after_s: float | None = None):
    """Run ``coro`` to completion on a fresh virtual-time loop (like ``asyncio.run``)."""
    with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(deadlock_grace_s, livelock_after_s)) as runner:
        return runner.run(coro)


def is_virtual(loop: asyncio.AbstractEventLoop | None = None) -> bool:
    loop = loop or asyncio.get_running_loop()
    return getattr(loop, "virtual", False)
