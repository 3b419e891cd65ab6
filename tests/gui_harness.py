"""Helpers of the GUI tests: a free TCP port, a ``hail run --gui`` (or ``hail replay``) process, and
headless Chromium driven by Playwright (Debian's ``/usr/bin/chromium``; Playwright cannot download
its own browsers here). Without the browser the browser tests skip, saying how to install it."""

from __future__ import annotations

import contextlib
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from px4_harness import _ephemeral_start

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("HAIL_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
INSTALL_HINT = "the browser tests need Chromium: apt-get install -y chromium (and pip install playwright)"
SHOT_COPY = Path("/tmp/hail_gui.png")  # one copy where a person can look at it


def tcp_port_free(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A free TCP port below the ephemeral range, with the next few free too (the GUI falls back)."""
    top = _ephemeral_start() - 10
    for _ in range(200):
        port = random.randint(20000, top)
        if all(tcp_port_free(port + i, host) for i in range(3)):
            return port
    raise RuntimeError(f"no free TCP port on {host}")


def need_browser():
    """Playwright's sync API, or a skip saying how to get the browser."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing: {INSTALL_HINT}")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip(f"playwright is not installed: {INSTALL_HINT}")
    return sync_playwright


@contextlib.contextmanager
def browser_page(width: int = 1400, height: int = 800):
    """A page of a fresh headless Chromium (its own profile folder, removed afterwards)."""
    sync_playwright = need_browser()
    profile = tempfile.mkdtemp(prefix="hail-chromium-")
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                       args=CHROMIUM_ARGS, viewport={"width": width, "height": height})
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.errors = []
                page.on("pageerror", lambda e: page.errors.append(str(e)))
                yield page
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


class HailProcess:
    """``python -m hail.cli ARGS``; waits for the GUI's address line."""

    def __init__(self, args: list[str], cwd: Path, timeout_s: float = 30.0):
        self.proc = subprocess.Popen([sys.executable, "-m", "hail.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1)
        self.err_lines: list[str] = []
        self.out_lines: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(self.proc.stderr, self.err_lines), daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stdout, self.out_lines), daemon=True)]
        for t in self._readers:
            t.start()
        deadline = time.monotonic() + timeout_s
        self.url = None
        while self.url is None:
            for line in list(self.err_lines):
                m = re.search(r"GUI at (\S+)", line)
                if m:
                    self.url = m.group(1)
            if self.url is None:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError(f"hail did not start its GUI: {''.join(self.err_lines)[-2000:]}")
                time.sleep(0.05)

    @staticmethod
    def _read(stream, lines):
        for line in stream:
            lines.append(line)

    def wait(self, timeout_s: float = 60.0) -> int:
        rc = self.proc.wait(timeout_s)
        for t in self._readers:
            t.join(5)
        return rc

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        return self.wait()


def save_shot(page, folder: Path, name: str) -> Path:
    path = folder / name
    page.screenshot(path=str(path))
    shutil.copyfile(path, SHOT_COPY)
    return path
