"""pytest plugin (entry point ``pytest11``): ``async def`` tests run on the virtual-time loop.

Mark a test ``@pytest.mark.realtime`` to run it on the ordinary asyncio loop
instead (for emulators and real sockets).
"""

from __future__ import annotations

import asyncio
import inspect

import pytest

from ..vloop import run_virtual


def pytest_configure(config):
    config.addinivalue_line("markers", "realtime: run this async test on the ordinary asyncio loop")


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    fn = pyfuncitem.obj
    if not inspect.iscoroutinefunction(fn):
        return None
    kwargs = {name: pyfuncitem.funcargs[name] for name in pyfuncitem._fixtureinfo.argnames}
    if pyfuncitem.get_closest_marker("realtime"):
        asyncio.run(fn(**kwargs))
    else:
        run_virtual(fn(**kwargs))
    return True


@pytest.fixture
def virtual_run():
    """``virtual_run(coro)`` runs a coroutine on a fresh virtual-time loop and returns its result."""
    return run_virtual
