"""A console-shaped operator for tests: runs ``script(swarm)`` from the moment the runner attaches
it, as a person at the console would, and is cancelled and awaited when the runner detaches it."""

from __future__ import annotations

import asyncio


class Operator:
    stop_requested = False

    def __init__(self, script):
        self.script = script
        self.task: asyncio.Task | None = None

    def attach(self, swarm, cfg, stop=None) -> None:
        self.task = asyncio.get_running_loop().create_task(self.script(swarm))

    async def detach(self) -> None:
        if self.task is not None:
            self.task.cancel()
            await asyncio.gather(self.task, return_exceptions=True)
