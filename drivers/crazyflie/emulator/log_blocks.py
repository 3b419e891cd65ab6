"""Log blocks: create, append, start, stop, delete, reset; and the data packets they send.

Settings (channel 1) replies are ``[command, block_id, error]`` as the firmware sends
them (0 on success; errno codes cflib knows: EEXIST for a block id in use, ENOENT for an
unknown block or variable, E2BIG when the data would not fit one packet, ENOMEM beyond
16 blocks or 128 variables). A create or append carries ``(type byte, variable id)``
pairs: v2 with a 16-bit id (commands 6 and 7), v1 with an 8-bit one (0 and 1). The low
nibble of the type byte is the type the value is sent as (the high nibble, how it is
stored, comes from the TOC). A data packet (channel 2) is ``[block_id, t0, t1, t2,
values...]``: a 24-bit millisecond timestamp of the vehicle's clock, then each variable
packed as asked, in order.
"""

from __future__ import annotations

import errno
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from . import toc as T

SETTINGS_CHANNEL, DATA_CHANNEL = 1, 2
CMD_CREATE_V1, CMD_APPEND_V1, CMD_DELETE, CMD_START, CMD_STOP, CMD_RESET = 0, 1, 2, 3, 4, 5
CMD_CREATE_V2, CMD_APPEND_V2 = 6, 7
MAX_PAYLOAD = 26  # 30 bytes of CRTP payload minus the block id and the timestamp

_SIZES = {t: struct.calcsize(f) for t, f in T.LOG_FORMATS.items()}
_INT_LIMITS = {T.LOG_UINT8: (0, 255), T.LOG_UINT16: (0, 65535), T.LOG_UINT32: (0, 2**32 - 1),
               T.LOG_INT8: (-128, 127), T.LOG_INT16: (-32768, 32767), T.LOG_INT32: (-2**31, 2**31 - 1)}


@dataclass
class Block:
    ident: int
    ops: list[tuple[int, int]] = field(default_factory=list)  # (variable index, type sent)
    period_ms: int = 0
    started: bool = False

    @property
    def size(self) -> int:
        return sum(_SIZES[t] for _, t in self.ops)


def encode_value(type_id: int, value: float) -> bytes:
    """``value`` as the firmware converts it to the type asked for: floats as float32/FP16,
    integers truncated toward zero and saturated."""
    fmt = T.LOG_FORMATS[type_id]
    if type_id in (T.LOG_FLOAT, T.LOG_FP16):
        v = float(value)
        if type_id == T.LOG_FP16 and math.isfinite(v):
            v = max(-65504.0, min(65504.0, v))
        return struct.pack(fmt, v)
    lo, hi = _INT_LIMITS[type_id]
    v = 0 if not math.isfinite(value) else int(value)
    return struct.pack(fmt, max(lo, min(hi, v)))


class LogBlocks:
    """The blocks a vehicle holds. ``on_change(block)`` is called when a block starts, stops
    (or is restarted with a new period) or goes away, so the owner can (re)schedule it."""

    def __init__(self, toc: T.Toc, on_change: Callable[[Block], None] | None = None):
        self.toc = toc
        self.blocks: dict[int, Block] = {}
        self._on_change = on_change or (lambda block: None)

    def _n_ops(self) -> int:
        return sum(len(b.ops) for b in self.blocks.values())

    def _add_ops(self, block: Block, raw: bytes, v2: bool) -> int:
        step = 3 if v2 else 2
        if len(raw) % step:
            return errno.EINVAL
        ops = []
        for i in range(0, len(raw), step):
            type_id = raw[i] & 0x0F
            ident = (raw[i + 1] | raw[i + 2] << 8) if v2 else raw[i + 1]
            if type_id not in T.LOG_FORMATS or ident >= len(self.toc):
                return errno.ENOENT
            ops.append((ident, type_id))
        if block.size + sum(_SIZES[t] for _, t in ops) > MAX_PAYLOAD:
            return errno.E2BIG
        if self._n_ops() + len(ops) > T.LOG_MAX_OPS:
            return errno.ENOMEM
        block.ops.extend(ops)
        return 0

    def answer(self, data: bytes) -> bytes | None:
        """The settings-channel reply to one command (None for an empty packet)."""
        if not data:
            return None
        cmd = data[0]
        ident = data[1] if len(data) > 1 else 0
        return bytes((cmd, ident, self._do(cmd, ident, data[2:])))

    def _do(self, cmd: int, ident: int, rest: bytes) -> int:
        if cmd in (CMD_CREATE_V1, CMD_CREATE_V2):
            if ident in self.blocks:
                return errno.EEXIST
            if len(self.blocks) >= T.LOG_MAX_BLOCKS:
                return errno.ENOMEM
            block = Block(ident)
            err = self._add_ops(block, rest, cmd == CMD_CREATE_V2)
            if err == 0:
                self.blocks[ident] = block
            return err
        if cmd in (CMD_APPEND_V1, CMD_APPEND_V2):
            block = self.blocks.get(ident)
            if block is None:
                return errno.ENOENT
            return self._add_ops(block, rest, cmd == CMD_APPEND_V2)
        if cmd == CMD_DELETE:
            block = self.blocks.pop(ident, None)
            if block is None:
                return errno.ENOENT
            block.started = False
            self._on_change(block)
            return 0
        if cmd == CMD_START:
            block = self.blocks.get(ident)
            if block is None:
                return errno.ENOENT
            block.period_ms = max(1, rest[0] if rest else 1) * 10
            block.started = True
            self._on_change(block)
            return 0
        if cmd == CMD_STOP:
            block = self.blocks.get(ident)
            if block is None:
                return errno.ENOENT
            block.started = False
            self._on_change(block)
            return 0
        if cmd == CMD_RESET:
            for block in list(self.blocks.values()):
                block.started = False
                self._on_change(block)
            self.blocks.clear()
            return 0
        return errno.ENOEXEC

    @staticmethod
    def pack(block: Block, timestamp_ms: int, values: Sequence[float]) -> bytes:
        """The data payload of ``block``; ``values[i]`` is TOC variable i's value now (only the
        block's variables are read)."""
        ts = timestamp_ms & 0xFFFFFF
        out = bytearray((block.ident, ts & 0xFF, (ts >> 8) & 0xFF, ts >> 16))
        for ident, type_id in block.ops:
            out += encode_value(type_id, values[ident])
        return bytes(out)
