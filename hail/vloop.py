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

import _signal
import asyncio
import atexit
import contextvars
import ctypes
import functools
import heapq
import itertools
import math
import os
import selectors
import signal
import threading
import time
from asyncio import format_helpers

from .errors import DeadlockError, LivelockError

# The virtual loop running in each thread, by thread id (what the watchdog looks at); ``running.loop``
# is the calling thread's, which ``hail.clock.now()`` reads instead of ``asyncio.get_running_loop()``
# (on 3.11 a getpid system call; a run reads the clock ~30 times a ferry leg).
running_loops: dict[int, "VirtualTimeLoop"] = {}


class _LoopNow:
    """``running.now_s`` in a thread where no virtual loop runs: the running loop's clock from its epoch."""

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        loop = asyncio.get_running_loop()
        return loop.time() - getattr(loop, "_hail_epoch_s", 0.0)


class _Running(threading.local):
    loop: "VirtualTimeLoop | None" = None  # the same, for the calling thread (one attribute read)
    # While a virtual loop runs in this thread, an attribute of the thread's own that shadows this:
    # the loop's time from its epoch, rewritten whenever either changes (hail.clock.now() reads it
    # ~30 times a ferry leg; the loop's clock moves about once).
    now_s = _LoopNow()


running = _Running()


def expire(fut: asyncio.Future, expired: list) -> None:
    """A wait's deadline timer callback: mark ``expired`` and wake ``fut`` (with None) if still waiting."""
    expired.append(True)
    if not fut.done():
        fut.set_result(None)


def arm_expiry(loop: asyncio.AbstractEventLoop, timeout_s: float | None, fut: asyncio.Future,
               expired: list) -> asyncio.Handle | None:
    """The deadline of a wait on ``fut``: ``expire(fut, expired)`` after ``timeout_s`` (None: no deadline).

    Not ``asyncio.timeout``, which cancels and uncancels the waiting task; but scheduled exactly as
    that would be (the same deadline, and call_soon when already due), so runs are unchanged."""
    if timeout_s is None:
        return None
    now_s = loop.time()  # one read: the loop's time does not move within a callback
    when = now_s + timeout_s
    return loop.call_at(when, expire, fut, expired) if when > now_s else loop.call_soon(expire, fut, expired)


def running_loop() -> asyncio.AbstractEventLoop:
    """``asyncio.get_running_loop()``, cheaply when a virtual loop runs in this thread (no getpid)."""
    return running.loop or asyncio.get_running_loop()


_current_tasks = asyncio.tasks._current_tasks  # what asyncio.current_task(loop) reads (Python on 3.11)


def current_task() -> asyncio.Task | None:
    """``asyncio.current_task()``, without its ``get_running_loop()`` when a virtual loop runs here."""
    return _current_tasks.get(running.loop or asyncio.get_running_loop())

_POLL_EVERY = 64  # busy iterations (and clock advances) between real polls of the file descriptors
_MAX_SELECT_S = 24 * 3600.0  # asyncio's MAXIMUM_SELECT_TIMEOUT: one advance jumps at most this far
# asyncio's thresholds for sweeping cancelled timers out of the heap (the same, so the heap is the same)
_MIN_SCHEDULED_TIMER_HANDLES = 100
_MIN_CANCELLED_TIMER_HANDLES_FRACTION = 0.5
LIVELOCK_AFTER_S = 20.0  # wall seconds without the virtual clock advancing: far beyond any sane callback burst
_SIGNAL_BUSY_S = 1.0  # a signal arriving while one callback has run this long interrupts that callback
_PACED_WAIT_S = 0.1  # paced: one real wait at most this long, so the watchdogs see the clock move
_PACED_MAX_LAG_S = 0.5  # paced: wall seconds behind schedule after which the pace is re-anchored


_new_handle = object.__new__  # a handle without Handle.__init__'s frame and get_debug() call
_copy_context = contextvars.copy_context


class _TimerHandle(asyncio.TimerHandle):
    """``asyncio.TimerHandle`` with a cancel that, outside debug mode, does the same bookkeeping
    (the loop's cancelled-timer count, the dropped callback) without three nested calls."""

    __slots__ = ()

    def cancel(self):
        if self._cancelled:
            return
        loop = self._loop
        if loop._debug:  # asyncio's own path: it keeps the handle's repr for the slow-callback log
            super().cancel()
            return
        if self._scheduled:  # BaseEventLoop._timer_handle_cancelled
            loop._timer_cancelled_count += 1
        self._cancelled = True
        self._callback = None
        self._args = None


_TimerHandle.__name__ = "TimerHandle"  # what a handle's repr shows


def _callback_failed(handle: asyncio.Handle, exc: BaseException) -> None:
    """What ``Handle._run`` does when its callback raises (the loop runs handles inline)."""
    cb = format_helpers._format_callback_source(handle._callback, handle._args)
    context = {"message": f"Exception in callback {cb}", "exception": exc, "handle": handle}
    if handle._source_traceback:
        context["source_traceback"] = handle._source_traceback
    handle._loop.call_exception_handler(context)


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
            loop._advance(timeout_s, time.monotonic())  # lands exactly on the timer's deadline
        elif allowed_v > now_v:
            loop._advance(allowed_v - now_v, time.monotonic())
        else:
            loop._progress_wall_s = time.monotonic()
        return events


class _VirtualSelector(selectors.BaseSelector):
    """Wraps the real selector; turns waiting into advancing the loop's clock."""

    def __init__(self, loop_ref: "VirtualTimeLoop", deadlock_grace_s: float):
        self._real = selectors.DefaultSelector()
        self._zero_polls = 0
        self._advances = 0  # clock advances since the last real poll (the loop's own iteration)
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
            self._loop._advance(timeout, time.monotonic())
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
    _woken = False  # something wrote to the self-pipe since the last real poll

    def __init__(self, deadlock_grace_s: float = 0.25, livelock_after_s: float | None = None,
                 rate: float | None = None):
        self._virtual_now_s = 0.0
        self.pacer: _Pacer | None = None  # None: as fast as the callbacks run
        self.livelock_after_s = LIVELOCK_AFTER_S if livelock_after_s is None else livelock_after_s
        self._progress_wall_s = time.monotonic()  # last clock advance (or wait for real events)
        self._step_wall_s = self._progress_wall_s  # start of the current loop iteration
        self._loop_thread_id: int | None = None
        self._timer_seq = itertools.count()  # ties in the timer heap go in scheduling order
        super().__init__(selector=_VirtualSelector(self, deadlock_grace_s))
        self.virtual = True
        # C-level callables in place of three one-line methods: every Future and Task asks the loop
        # get_debug() from C, and a Python method called from C costs a full interpreter entry.
        self.get_debug = functools.partial(getattr, self, "_debug")
        self.time = functools.partial(getattr, self, "_virtual_now_s")
        self.create_future = functools.partial(asyncio.Future, loop=self)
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

    def call_at(self, when, callback, *args, context=None):
        """``BaseEventLoop.call_at``, with the heap holding ``(when, sequence, handle)``: heap order by a
        float compare in C instead of ``TimerHandle.__lt__`` in Python, ties in scheduling order."""
        if when is None:
            raise TypeError("when cannot be None")
        if self._debug or self._closed:
            timer = self._checked_call_at(when, callback, args, context)
            if timer._source_traceback:  # it ends at the caller, as asyncio's does
                del timer._source_traceback[-1]
            return timer
        # TimerHandle(when, callback, args, self, context) outside debug mode, field for field
        timer = _new_handle(_TimerHandle)
        timer._context = _copy_context() if context is None else context
        timer._loop = self
        timer._callback = callback
        timer._args = args
        timer._cancelled = False
        timer._repr = None
        timer._source_traceback = None
        timer._when = when
        heapq.heappush(self._scheduled, (when, next(self._timer_seq), timer))
        timer._scheduled = True
        return timer

    def _checked_call_at(self, when, callback, args, context):
        """``call_at`` with asyncio's checks and, in debug mode, the handle's source traceback."""
        self._check_closed()
        if self._debug:
            self._check_thread()
            self._check_callback(callback, "call_at")
        timer = asyncio.TimerHandle(when, callback, args, self, context)
        if timer._source_traceback:
            del timer._source_traceback[-1]
        heapq.heappush(self._scheduled, (timer._when, next(self._timer_seq), timer))
        timer._scheduled = True
        return timer

    def call_later(self, delay, callback, *args, context=None):
        """``BaseEventLoop.call_later``, reading the virtual clock directly."""
        if delay is None:
            raise TypeError("delay must not be None")
        timer = self.call_at(self._virtual_now_s + delay, callback, *args, context=context)
        if timer._source_traceback:
            del timer._source_traceback[-1]
        return timer

    def call_soon(self, callback, *args, context=None):
        """``BaseEventLoop.call_soon``; outside debug mode the ``Handle`` is built and queued here
        (the same fields, no ``_check_closed``/``_call_soon``/``get_debug`` calls)."""
        if self._debug or self._closed:
            handle = super().call_soon(callback, *args, context=context)
            if handle._source_traceback:  # it ends at the caller, as asyncio's does
                del handle._source_traceback[-1]
            return handle
        handle = _new_handle(asyncio.Handle)
        handle._context = _copy_context() if context is None else context
        handle._loop = self
        handle._callback = callback
        handle._args = args
        handle._cancelled = False
        handle._repr = None
        handle._source_traceback = None
        self._ready.append(handle)
        return handle

    def _run_once(self):
        """One iteration, as ``BaseEventLoop._run_once`` does it (on this loop's heap of
        ``(when, sequence, handle)``), with the virtual selector's work inline: the clock jumps to
        the next timer (or, paced, waits for the wall to let it), and the real selector is polled
        only every ``_POLL_EVERY`` iterations, when a signal or a thread wrote to the self-pipe, or
        when nothing at all is scheduled."""
        self._step_wall_s = time.monotonic()
        scheduled = self._scheduled
        count = len(scheduled)
        if count > _MIN_SCHEDULED_TIMER_HANDLES and \
                self._timer_cancelled_count / count > _MIN_CANCELLED_TIMER_HANDLES_FRACTION:
            kept = []
            for entry in scheduled:
                if entry[2]._cancelled:
                    entry[2]._scheduled = False
                else:
                    kept.append(entry)
            heapq.heapify(kept)
            self._scheduled = scheduled = kept
            self._timer_cancelled_count = 0
        else:
            while scheduled and scheduled[0][2]._cancelled:
                self._timer_cancelled_count -= 1
                heapq.heappop(scheduled)[2]._scheduled = False

        ready = self._ready
        selector = self._selector
        if not (ready or self._stopping) and scheduled and (timeout := scheduled[0][0] - self._virtual_now_s) > 0:
            if timeout > _MAX_SELECT_S:
                timeout = _MAX_SELECT_S
            if self.pacer is not None:  # a real wait on the sockets, as long as the wall allows
                self._process_events(self.pacer.wait(self, selector._real, timeout))
            else:
                self._advance(timeout, self._step_wall_s)  # this iteration's wall time: microseconds old
                selector._advances += 1
                if selector._advances >= _POLL_EVERY or self._woken:  # a signal or a thread wrote to the self-pipe
                    selector._advances = 0
                    self._woken = False
                    self._process_events(selector._real.select(0))
        elif ready or self._stopping or scheduled:
            if scheduled and scheduled[0][0] <= self._virtual_now_s:  # else _unstick has nothing to do
                self._unstick()
            selector._zero_polls += 1
            if selector._zero_polls >= _POLL_EVERY:
                selector._zero_polls = 0
                self._check_livelock()
                self._process_events(selector._real.select(0))
        else:
            self._process_events(selector.select(None))  # waits for a thread or a signal, or DeadlockError

        end_s = self._virtual_now_s + self._clock_resolution
        while scheduled:
            entry = scheduled[0]
            if entry[0] >= end_s:
                break
            heapq.heappop(scheduled)
            handle = entry[2]
            handle._scheduled = False
            ready.append(handle)
        popleft = ready.popleft
        for _ in range(len(ready)):
            handle = popleft()
            if handle._cancelled:
                continue
            try:  # Handle._run, inline
                handle._context.run(handle._callback, *handle._args)
            except (SystemExit, KeyboardInterrupt):
                raise
            except BaseException as exc:
                _callback_failed(handle, exc)
        handle = entry = None  # breaks a cycle when an exception occurs

    def run_forever(self):
        self._loop_thread_id = thread_id = threading.get_ident()
        self._progress_wall_s = self._step_wall_s = time.monotonic()
        with _watchdog.lock:
            outer = running_loops.get(thread_id)
            running_loops[thread_id] = self
        running.loop = self
        self._publish_now()
        _watchdog.ensure(self)
        try:
            super().run_forever()
        finally:
            with _watchdog.lock:  # never interrupted once it has left the table
                if outer is None:
                    running_loops.pop(thread_id, None)
                else:
                    running_loops[thread_id] = outer
                running.loop = outer
                if outer is None:
                    running.__dict__.pop("now_s", None)  # back to the running (real) loop's clock
                else:
                    outer._publish_now()

    def reusable(self) -> bool:
        """Nothing of the last run is left on this loop (what ``run_reusing`` checks before a reset):
        a fresh loop would differ from it only in its clock and counters."""
        return (not self._closed and not self.is_running() and not self._ready and not self._stopping
                and all(entry[2]._cancelled for entry in self._scheduled)
                and not self._asyncgens and self._default_executor is None and not self._signal_handlers
                and len(self._selector.get_map()) == 1  # the self-pipe only
                and self._exception_handler is None and self._task_factory is None and not self._debug
                and self.pacer is None and not asyncio.all_tasks(self))

    def reset(self) -> None:
        """The clock back to 0 and the counters to their start (a ``reusable`` loop only)."""
        for entry in self._scheduled:  # cancelled timers: they would never run
            entry[2]._scheduled = False
        self._scheduled = []
        self._timer_cancelled_count = 0
        self._timer_seq = itertools.count()
        self._virtual_now_s = 0.0
        self.__dict__.pop("_hail_epoch_s", None)  # the class's 0.0, as on a new loop
        self._selector._zero_polls = self._selector._advances = 0
        self._progress_wall_s = self._step_wall_s = time.monotonic()

    def _publish_now(self) -> None:
        """What ``hail.clock.now()`` reads in this loop's thread: the clock from the run's epoch."""
        running.now_s = self._virtual_now_s - self._hail_epoch_s

    def set_epoch(self) -> None:
        """``hail.clock.set_epoch``: ``now()`` reads 0 from this instant. From the loop's own thread
        (or before it runs): the published ``now()`` is that thread's."""
        if self.is_running() and running.loop is not self:
            raise RuntimeError("set the epoch of a running virtual loop from its own thread")
        self._hail_epoch_s = self._virtual_now_s
        if running.loop is self:
            self._publish_now()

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

    def _write_to_self(self):
        self._woken = True  # poll the real selector at the next clock advance, not 64 later
        super()._write_to_self()

    def _on_signal(self, signum, frame) -> None:
        self._woken = True
        busy_s = time.monotonic() - self._step_wall_s
        if busy_s > _SIGNAL_BUSY_S:
            self._step_wall_s = time.monotonic()
            raise self._livelock_error(f"a callback ran {busy_s:.1f} s without yielding; "
                                       f"interrupted by {signal.Signals(signum).name}")

    def time(self) -> float:
        return self._virtual_now_s

    def _advance(self, dt_s: float, wall_s: float) -> None:
        """Move the clock ``dt_s`` ahead; ``wall_s`` is the (recent) wall time of this progress."""
        target_s = self._virtual_now_s + dt_s
        # Land exactly on the next timer's deadline so repeated sleeps do not drift.
        scheduled = self._scheduled
        if scheduled and abs(scheduled[0][0] - target_s) < 1e-6:
            target_s = max(target_s, scheduled[0][0])
        self._virtual_now_s = target_s
        self._progress_wall_s = wall_s
        self._unstick()
        running.now_s = self._virtual_now_s - self._hail_epoch_s  # _publish_now, inline

    def _unstick(self) -> None:
        """asyncio runs a timer once ``when < time() + clock resolution``. Past ~2**24 s that sum rounds
        back to ``time()``, and a timer due exactly now would never run (a livelock): step one
        representable value past it."""
        scheduled = self._scheduled
        now_s = self._virtual_now_s
        if scheduled and scheduled[0][0] <= now_s and now_s + self._clock_resolution <= scheduled[0][0]:
            self._virtual_now_s = math.nextafter(now_s, math.inf)
            self._publish_now()


class _Watchdog:
    """One thread per process watches every virtual loop running in it (not a thread per run):
    a callback that never returns cannot be seen from inside its loop, so ``LivelockError`` is
    raised inside it from here (the loop's next iteration resets the stall)."""

    def __init__(self):
        self.lock = threading.Lock()
        self._pid: int | None = None
        self._wake = threading.Event()

    def ensure(self, loop: "VirtualTimeLoop") -> None:
        pid = os.getpid()
        if self._pid != pid:  # the first loop here, or a forked child (the parent's thread did not come along)
            self._pid = pid
            self.lock = threading.Lock()
            self._wake = threading.Event()
            threading.Thread(target=self._watch, args=(pid, self._wake), name="hail-vloop-watchdog",
                             daemon=True).start()
        elif min(1.0, loop.livelock_after_s / 4) < 1.0:
            self._wake.set()  # look again now: this loop wants a shorter period

    def _watch(self, pid: int, wake: threading.Event) -> None:
        while self._pid == pid:
            period_s = min([1.0] + [min(1.0, lp.livelock_after_s / 4) for lp in list(running_loops.values())])
            wake.wait(period_s)
            wake.clear()
            with self.lock:
                for lp in list(running_loops.values()):
                    if time.monotonic() - lp._step_wall_s > lp.livelock_after_s:
                        lp._step_wall_s = time.monotonic()
                        lp._interrupt_callback()


_watchdog = _Watchdog()


def new_virtual_loop(deadlock_grace_s: float = 0.25, livelock_after_s: float | None = None,
                     rate: float | None = None) -> VirtualTimeLoop:
    return VirtualTimeLoop(deadlock_grace_s, livelock_after_s, rate)


class _Spare:
    """The main thread's virtual loop kept between runs (``run_reusing``), with the process that
    made it: a forked child must not use, nor close, its parent's (the epoll set is shared)."""

    loop: VirtualTimeLoop | None = None
    pid = 0
    inherited: list[VirtualTimeLoop] = []  # a parent's loops a forked child keeps, never closes


_spare = _Spare()


def _take_spare() -> VirtualTimeLoop:
    loop, _spare.loop = _spare.loop, None
    if loop is not None and _spare.pid != os.getpid():
        _Spare.inherited.append(loop)
        loop = None
    return loop if loop is not None else VirtualTimeLoop()


def _close_spare() -> None:
    loop, _spare.loop = _spare.loop, None
    if loop is not None and _spare.pid == os.getpid():
        loop.close()


atexit.register(_close_spare)


def run_reusing(coro):
    """``asyncio.Runner(loop_factory=VirtualTimeLoop).run(coro)``, step for step, on a loop reused
    between the runs of the main thread: a loop whose run left nothing behind (no task, handle,
    timer, reader, signal handler, async generator or executor) is reset to time 0 and kept for
    the next, not closed and rebuilt (a self-pipe, a selector), and the two extra
    ``run_until_complete`` of the runner's close have nothing to do. The reset loop is, to a run,
    a new one: same clock from 0, empty heap, sequence numbers from 0, so a run's results depend
    on its own seed only. Any other thread runs on a fresh loop each time."""
    if not asyncio.iscoroutine(coro):
        raise ValueError(f"a coroutine was expected, got {coro!r}")
    if asyncio.events._get_running_loop() is not None:
        coro.close()
        raise RuntimeError("Runner.run() cannot be called from a running event loop")
    if threading.current_thread() is not threading.main_thread():
        with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
            return runner.run(coro)
    loop = _take_spare()
    try:
        return _run_main(loop, coro)
    finally:
        if loop.reusable():
            loop.reset()
            _spare.loop, _spare.pid = loop, os.getpid()
        else:
            _shut_down(loop)


class _SigintCancels:
    """``asyncio.Runner``'s Ctrl-C handling: the first SIGINT cancels the main task (the run stops
    cleanly, then ``KeyboardInterrupt``), a second raises at once. Handlers are read through
    ``_signal``: ``signal.getsignal`` would look a partial up in an enum, and repr the task to fail."""

    def __init__(self, loop: VirtualTimeLoop, task: asyncio.Task):
        self.loop, self.task, self.count = loop, task, 0

    def __call__(self, signum, frame):
        self.count += 1
        if self.count == 1 and not self.task.done():
            self.task.cancel()
            self.loop.call_soon_threadsafe(lambda: None)  # wake a loop blocked in a real wait
            return
        raise KeyboardInterrupt()


def _run_main(loop: VirtualTimeLoop, coro):
    """``Runner.run``: the main task in a copy of the caller's context, Ctrl-C cancelling it."""
    task = loop.create_task(coro, context=contextvars.copy_context())
    handler = None
    if _signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        handler = _SigintCancels(loop, task)
        try:
            _signal.signal(signal.SIGINT, handler)
        except ValueError:  # an embedded interpreter without signals
            handler = None
    try:
        return loop.run_until_complete(task)
    except asyncio.CancelledError:
        if handler is not None and handler.count > 0 and task.uncancel() == 0:
            raise KeyboardInterrupt()
        raise
    finally:
        if handler is not None and _signal.getsignal(signal.SIGINT) is handler:
            _signal.signal(signal.SIGINT, signal.default_int_handler)


def _shut_down(loop: VirtualTimeLoop) -> None:
    """``Runner.close``: cancel what is left, finish the async generators and the executor, close."""
    try:
        asyncio.runners._cancel_all_tasks(loop)
        loop.run_until_complete(loop.shutdown_asyncgens())
        loop.run_until_complete(loop.shutdown_default_executor())
    finally:
        loop.close()


def run_virtual(coro, *, deadlock_grace_s: float = 0.25, livelock_after_s: float | None = None):
    """Run ``coro`` to completion on a fresh virtual-time loop (like ``asyncio.run``)."""
    with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(deadlock_grace_s, livelock_after_s)) as runner:
        return runner.run(coro)


def is_virtual(loop: asyncio.AbstractEventLoop | None = None) -> bool:
    loop = loop or asyncio.get_running_loop()
    return getattr(loop, "virtual", False)
