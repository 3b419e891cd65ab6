"""Terminal display and operator console for ``hail run``.

``TerminalReporter`` shows a progress bar for virtual-time runs and a live
status line per vehicle for real-time runs (on stderr). ``OperatorConsole``
reads operator commands from stdin during a real-time run: Autonomy Mode on/off,
launch, hold, land, status.
"""

from __future__ import annotations

import asyncio
import os
import shlex
import sys
import time
from typing import TextIO

from .errors import HailError

MAX_LINE_BYTES = 4096  # an operator command is a few words; anything longer is refused unread
_READ_BYTES = 65536

HELP = ("commands: auto on|off [ID] | launch | hold [ID] | land [ID] | takeoff ID ALT_M | "
        "goto ID X Y Z SPEED | velocity ID VX VY VZ | status | stop | help")


def status_line(v) -> str:
    s = v.state
    p = s.position
    bat = f" bat {s.battery_fraction * 100:.0f}%" if s.battery_fraction is not None else ""
    flags = ("AUTO" if s.autonomy else "manual") + ("" if s.ready else f" not ready: {s.not_ready_reason}")
    return (f"{v.id:>8} {s.mode or '-':<8} ({p.x:7.1f}, {p.y:7.1f}, {p.z:5.1f}) m "
            f"{s.speed_m_s:4.1f} m/s{bat}  {flags}")


class TerminalReporter:
    """Follows the run's event stream for command refusals and shows them under the status lines."""

    def __init__(self, stream: TextIO | None = None, min_interval_s: float = 0.2):
        self.out = stream or sys.stderr
        self.min_interval_s = min_interval_s
        self._last_wall = 0.0
        self._virtual = True
        self._duration_s = 1.0
        self._tty = self.out.isatty()
        self._lines = 0
        self._swarm = ()
        self._refusals = None  # the event subscription (commands only)
        self._last_refusal: dict[str, str] = {}

    def started(self, run, virtual: bool) -> None:
        self._virtual, self._duration_s, self._swarm = virtual, run.config.run.duration_s, run.swarm
        # Bounded and drop-oldest: a flood of refusals never slows the run; the newest per vehicle is shown.
        self._refusals = run.events.subscribe(["command"], maxlen=64)

    def _note_refusals(self) -> None:
        while self._refusals is not None and (event := self._refusals.get_nowait()) is not None:
            rec = event.record
            if not rec["accepted"]:
                self._last_refusal[rec["vehicle"]] = f"{rec['command']}: {rec['reason']}: {rec['detail']}"

    def tick(self, now_s: float, force: bool = False) -> None:
        swarm = self._swarm
        wall = time.monotonic()
        if not force and wall - self._last_wall < (self.min_interval_s if self._virtual else 0.9):
            return
        self._last_wall = wall
        if self._virtual:
            frac = min(1.0, max(0.0, now_s / self._duration_s))
            bar = "#" * int(frac * 30)
            text = f"[{bar:<30}] {frac * 100:5.1f}%  t={now_s:8.1f} / {self._duration_s:g} s"
            self.out.write(("\r" + text) if self._tty else text + "\n")
        else:
            self._note_refusals()
            lines = [f"t={now_s:8.1f} s"] + [status_line(v) for v in swarm]
            lines += [f"{vid:>8} last refused: {why}" for vid, why in self._last_refusal.items()]
            if self._tty and self._lines:
                self.out.write(f"\x1b[{self._lines}F\x1b[J")
            self.out.write("\n".join(lines) + "\n")
            self._lines = len(lines)
        self.out.flush()

    def finished(self) -> None:
        if self._refusals is not None:
            self._refusals.close()
        if self._virtual and self._tty:
            self.out.write("\n")
            self.out.flush()


class OperatorConsole:
    """Operator commands from a text stream (stdin); the operator path never needs the gate."""

    def __init__(self, stream: TextIO | None = None, out: TextIO | None = None):
        self.stream = stream or sys.stdin
        self.out = out or sys.stderr
        self.swarm = None
        self.cfg = None
        self._reader_fd: int | None = None
        self._tasks: set[asyncio.Task] = set()
        self._stop = None
        self.stop_requested = False
        self._pending = b""  # bytes read after the last newline
        self._skipping = False  # inside an over-long line: drop up to its newline

    def attach(self, swarm, cfg, stop=None) -> None:
        self.swarm, self.cfg, self._stop = swarm, cfg, stop
        loop = asyncio.get_running_loop()
        if getattr(loop, "virtual", False):
            return  # no operator on virtual time
        try:
            fd = self.stream.fileno()
            loop.add_reader(fd, self._on_readable)
            self._reader_fd = fd
        except (OSError, ValueError, NotImplementedError, AttributeError):
            return
        self.say(HELP)

    def _stop_reading(self) -> None:
        if self._reader_fd is not None:
            asyncio.get_running_loop().remove_reader(self._reader_fd)
            self._reader_fd = None

    async def detach(self) -> None:
        """Stop reading, and end the commands still running (each is awaited)."""
        self._stop_reading()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def say(self, text: str) -> None:
        self.out.write(text + "\n")
        self.out.flush()

    def _on_readable(self) -> None:
        # One read of a readable fd returns what is there without waiting for a newline, so a
        # partial or endless line never blocks the loop; lines are split and bounded here.
        try:
            data = os.read(self._reader_fd, _READ_BYTES)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._stop_reading()
            return
        for line in self._lines(data):
            task = asyncio.get_running_loop().create_task(self.execute(line))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    def _lines(self, data: bytes) -> list[str]:
        """The complete lines in ``data`` (after what was pending), refusing over-long ones."""
        *complete, rest = (self._pending + data).split(b"\n")
        lines = []
        for raw in complete:
            if self._skipping:
                self._skipping = False  # the tail of a line already refused
            elif len(raw) > MAX_LINE_BYTES:
                self._refuse_long_line()
            else:
                lines.append(raw.decode("utf-8", errors="replace"))
        if self._skipping or len(rest) > MAX_LINE_BYTES:
            if not self._skipping:
                self._refuse_long_line()
            self._skipping, rest = True, b""
        self._pending = rest
        return lines

    def _refuse_long_line(self) -> None:
        self.say(f"error: line longer than {MAX_LINE_BYTES} bytes refused")

    async def execute(self, line: str) -> str:
        """Run one operator command; returns (and prints) the reply."""
        try:
            reply = await self._execute(shlex.split(line))
        except KeyError as exc:
            reply = f"error: no vehicle {exc}"
        except (HailError, ValueError, IndexError) as exc:
            reply = f"error: {exc}"
        if reply:
            self.say(reply)
        return reply

    async def _execute(self, words: list[str]) -> str:
        if not words:
            return ""
        cmd = words[0]
        if cmd == "help":
            return HELP
        if cmd == "status":
            return "\n".join(status_line(v) for v in self.swarm)
        if cmd == "stop":
            self.stop_requested = True
            if self._stop is not None:
                self._stop()
            return "stopping"
        return await swarm_command(self.swarm, self.cfg, words)


def _targets(swarm, args: list[str]):
    if not args or args[0] == "all":
        return list(swarm)
    return [swarm[args[0]]]


async def swarm_command(swarm, cfg, words: list[str]) -> str:
    """One operator command to the swarm, as words (``goto ferry1 1 2 1.5 0.5``), through the
    operator path; returns the reply. Raises what the command raises (``CommandRejected`` with
    its reason, ``KeyError`` for an unknown vehicle, ``ValueError``/``IndexError`` for bad words):
    the terminal console and the GUI each show it their way."""
    cmd, args = words[0], words[1:]
    if cmd == "auto":
        on = args[0] == "on"
        if args[0] not in ("on", "off"):
            raise ValueError("auto takes on or off")
        if len(args) == 1 and on:
            swarm.set_autonomy(True)
        else:
            for v in _targets(swarm, args[1:]):
                v.set_autonomy(on)
        return f"autonomy {'on' if on else 'off'}"
    if cmd == "launch":
        lc = cfg.run.launch
        plan = await swarm.launch(lc.altitude_m, lc.separation_m, lc.stagger_s, lc.highest_first,
                                  lc.timeout_s, lc.tolerance_m, autonomy=False, arm_timeout_s=lc.arm_timeout_s)
        return "launched: " + ", ".join(f"{k} at {a:g} m" for k, a in plan.items())
    if cmd in ("hold", "land"):
        for v in _targets(swarm, args):
            await getattr(v, cmd)()
        return f"{cmd} sent"
    if cmd == "takeoff":
        v = swarm[args[0]]
        await v.arm()
        await v.takeoff(float(args[1]))
        return f"{v.id} taking off"
    if cmd == "goto":
        v = swarm[args[0]]
        x, y, z, speed = (float(a) for a in args[1:5])
        await v.goto((x, y, z), speed)
        return f"{v.id} going to ({x:g}, {y:g}, {z:g})"
    if cmd == "velocity":
        v = swarm[args[0]]
        vx, vy, vz = (float(a) for a in args[1:4])
        await v.set_velocity((vx, vy, vz))
        return f"{v.id} at velocity ({vx:g}, {vy:g}, {vz:g}) m/s"
    raise ValueError(f"unknown command '{cmd}'; {HELP}")


class Consoles:
    """Several operator surfaces (the terminal and the GUI) as the one console a run takes."""

    def __init__(self, *consoles):
        self.consoles = [c for c in consoles if c is not None]

    @property
    def stop_requested(self) -> bool:
        return any(getattr(c, "stop_requested", False) for c in self.consoles)

    def attach(self, swarm, cfg, stop=None) -> None:
        for c in self.consoles:
            c.attach(swarm, cfg, stop=stop)

    async def detach(self) -> None:
        """Detach each one (each awaited, whatever another's failure)."""
        results = await asyncio.gather(*(c.detach() for c in self.consoles), return_exceptions=True)
        for r in results:
            if isinstance(r, BaseException):
                raise r
