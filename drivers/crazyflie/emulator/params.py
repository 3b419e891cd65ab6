"""The parameter table and the param port (TOC, read, write, set-by-name), firmware v2 style.

Replies, as cflib 0.1.34 parses them:
- read (channel 1) ``[id_lo, id_hi]`` -> ``[id_lo, id_hi, 0, value]`` (``[id_lo, id_hi, ENOENT]``
  for an unknown id);
- write (channel 2) ``[id_lo, id_hi, value]`` -> the same packet with the value now held
  (a read-only parameter answers its unchanged value);
- misc set-by-name (channel 3, command 0) ``[0, group\\0name\\0, type, value]`` ->
  ``[0, group\\0name\\0, error]``, then a value-updated notice ``[1, id_lo, id_hi, value]``.

A write calls the parameter's hook (e.g. ``stabilizer.stop`` stops the motors) after the
value is stored.
"""

from __future__ import annotations

import errno
import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from . import toc as T

READ_CHANNEL, WRITE_CHANNEL, MISC_CHANNEL = 1, 2, 3
MISC_SETBYNAME, MISC_VALUE_UPDATED = 0, 1

_INT_RANGES = {T.PARAM_INT8: (-2**7, 2**7 - 1), T.PARAM_INT16: (-2**15, 2**15 - 1),
               T.PARAM_INT32: (-2**31, 2**31 - 1), T.PARAM_INT64: (-2**63, 2**63 - 1),
               T.PARAM_UINT8: (0, 2**8 - 1), T.PARAM_UINT16: (0, 2**16 - 1), T.PARAM_UINT32: (0, 2**32 - 1),
               T.PARAM_UINT64: (0, 2**64 - 1)}


@dataclass
class Param:
    group: str
    name: str
    type: int  # a PARAM_* type, without flags
    value: float | int
    read_only: bool = False
    on_write: Callable[[float | int], None] | None = field(default=None, compare=False, repr=False)

    @property
    def fmt(self) -> str:
        return T.PARAM_FORMATS[self.type]

    @property
    def is_float(self) -> bool:
        return self.type in (T.PARAM_FP16, T.PARAM_FLOAT, T.PARAM_DOUBLE)

    def pack(self) -> bytes:
        return struct.pack(self.fmt, self.value)

    def coerce(self, value: float) -> float | int:
        """``value`` as this parameter's C type holds it (a float rounded to float32, an int wrapped)."""
        if self.is_float:
            return struct.unpack(self.fmt, struct.pack(self.fmt, float(value)))[0]
        if not math.isfinite(value):
            raise ValueError(f"{self.group}.{self.name}: not a finite number: {value!r}")
        lo, hi = _INT_RANGES[self.type]
        if not (lo <= value <= hi and float(value).is_integer()):
            raise ValueError(f"{self.group}.{self.name}: {value!r} is not an integer in [{lo}, {hi}]")
        return int(value)


class ParamTable:
    def __init__(self, params: Iterable[Param]):
        self.params = list(params)
        self.toc = T.Toc("param", [T.Entry(p.group, p.name, p.type | (T.PARAM_RONLY if p.read_only else 0))
                                   for p in self.params])
        self._by_name = {f"{p.group}.{p.name}": p for p in self.params}

    def __getitem__(self, full_name: str) -> Param:
        return self._by_name[full_name]

    def get(self, full_name: str) -> float | int:
        return self._by_name[full_name].value

    def lookup(self, full_name: str) -> Param | None:
        return self._by_name.get(full_name)

    def set(self, full_name: str, value: float) -> None:
        """Set from the emulator's side (command line): coerced, hooks not called."""
        p = self._by_name[full_name]
        p.value = p.coerce(value)

    def _write(self, p: Param, raw: bytes) -> bool:
        if p.read_only:
            return False
        try:
            (value,) = struct.unpack(p.fmt, raw[:struct.calcsize(p.fmt)])
        except struct.error:
            return False
        p.value = value
        if p.on_write is not None:
            p.on_write(value)
        return True

    def answer(self, channel: int, data: bytes) -> list[tuple[int, bytes]]:
        """The (channel, payload) replies to one packet on the param port."""
        if channel == T.TOC_CHANNEL:
            reply = self.toc.answer(data)
            return [] if reply is None else [(channel, reply)]
        if len(data) < 2 and channel != MISC_CHANNEL:
            return []
        if channel == READ_CHANNEL:
            ident = data[0] | data[1] << 8
            if ident >= len(self.params):
                return [(channel, data[:2] + bytes((errno.ENOENT,)))]
            return [(channel, data[:2] + b"\0" + self.params[ident].pack())]
        if channel == WRITE_CHANNEL:
            ident = data[0] | data[1] << 8
            if ident >= len(self.params):
                return []
            p = self.params[ident]
            self._write(p, data[2:])
            return [(channel, data[:2] + p.pack())]
        if channel == MISC_CHANNEL and data and data[0] == MISC_SETBYNAME:
            return self._set_by_name(data)
        return []

    def _set_by_name(self, data: bytes) -> list[tuple[int, bytes]]:
        parts = data[1:].split(b"\0", 2)
        if len(parts) < 3 or len(parts[2]) < 1:
            return []
        group, name, rest = parts
        names = data[1:1 + len(group) + len(name) + 2]
        full = f"{group.decode('ascii', 'replace')}.{name.decode('ascii', 'replace')}"
        p = self._by_name.get(full)
        if p is None:
            return [(MISC_CHANNEL, bytes((MISC_SETBYNAME,)) + names + bytes((errno.ENOENT,)))]
        if rest[0] != p.type:
            return [(MISC_CHANNEL, bytes((MISC_SETBYNAME,)) + names + bytes((errno.EINVAL,)))]
        if p.read_only:
            return [(MISC_CHANNEL, bytes((MISC_SETBYNAME,)) + names + bytes((errno.EACCES,)))]
        if not self._write(p, rest[1:]):
            return [(MISC_CHANNEL, bytes((MISC_SETBYNAME,)) + names + bytes((errno.EINVAL,)))]
        ident = self.params.index(p)
        return [(MISC_CHANNEL, bytes((MISC_SETBYNAME,)) + names + b"\0"),
                (MISC_CHANNEL, struct.pack("<BH", MISC_VALUE_UPDATED, ident) + p.pack())]
