"""The operator console reads stdin without ever blocking the run's loop: partial lines wait
in a buffer, every complete line runs, over-long lines are refused."""

from __future__ import annotations

import asyncio
import io
import os
import threading

from hail.console import MAX_LINE_BYTES, OperatorConsole


class Pipe:
    """An os.pipe whose read end feeds a console; writes from a thread, so a full pipe never blocks the test."""

    def __init__(self):
        r, w = os.pipe()
        self.read_end = os.fdopen(r, "r")
        self._w = w

    def write(self, data: bytes) -> threading.Thread:
        th = threading.Thread(target=os.write, args=(self._w, data), daemon=True)
        th.start()
        return th

    def close(self):
        os.close(self._w)
        self.read_end.close()


def console_on(pipe: Pipe):
    out = io.StringIO()
    stopped = asyncio.Event()
    console = OperatorConsole(pipe.read_end, out)
    console.attach(swarm=[], cfg=None, stop=stopped.set)
    return console, out, stopped


def run_real_time(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


def test_a_partial_line_does_not_block_the_loop():
    pipe = Pipe()
    loop_ran = threading.Event()
    outcome = {}

    def finish_line_later():
        # The rest of the line comes once the loop has run something else (or after 5 s if it is frozen).
        outcome["loop_ran_meanwhile"] = loop_ran.wait(5.0)
        os.write(pipe._w, b"p\nstop\n")

    async def main():
        console, out, stopped = console_on(pipe)
        pipe.write(b"hel").join()
        threading.Thread(target=finish_line_later, daemon=True).start()
        await asyncio.sleep(0.2)
        loop_ran.set()
        await stopped.wait()
        await console.detach()
        return out.getvalue()

    text = run_real_time(main())
    pipe.close()
    assert outcome["loop_ran_meanwhile"]
    assert "commands:" in text.split("\n", 1)[1]  # the completed "help" ran (the first line is the greeting)


def test_every_line_of_one_read_runs():
    pipe = Pipe()

    async def main():
        console, out, stopped = console_on(pipe)
        pipe.write(b"nope1\nnope2\nstop\n").join()
        await stopped.wait()
        await asyncio.sleep(0)
        await console.detach()
        return out.getvalue()

    text = run_real_time(main())
    pipe.close()
    assert "unknown command 'nope1'" in text and "unknown command 'nope2'" in text and "stopping" in text


def test_an_over_long_line_is_refused_and_the_next_one_runs():
    pipe = Pipe()

    async def main():
        console, out, stopped = console_on(pipe)
        writer = pipe.write(b"x" * 1_000_000 + b"\nstop\n")
        await stopped.wait()
        writer.join()
        await console.detach()
        return out.getvalue()

    text = run_real_time(main())
    pipe.close()
    assert text.count(f"line longer than {MAX_LINE_BYTES} bytes refused") == 1
    assert "stopping" in text and "xxxx" not in text
