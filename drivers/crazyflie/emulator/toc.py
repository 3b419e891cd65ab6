"""Tables of contents (log and param) in the v2 protocol, with the CRC cflib caches them by.

An entry is a group, a name and a type byte. The v2 info reply carries the entry count
(uint16) and a CRC32 of the whole table; cflib's TOC cache is keyed by that CRC alone, so
it must change whenever an entry is added, removed, renamed or retyped (the firmware
hashes its table the same way) and the log and param tables must not collide.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

TOC_CHANNEL = 0
CMD_GET_ITEM_V1 = 0
CMD_GET_INFO_V1 = 1
CMD_GET_ITEM_V2 = 2
CMD_GET_INFO_V2 = 3

# log variable types (cflib LogTocElement.types)
LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT, LOG_FP16 = 1, 2, 3, 4, 5, 6, 7, 8
LOG_FORMATS = {LOG_UINT8: "<B", LOG_UINT16: "<H", LOG_UINT32: "<L", LOG_INT8: "<b", LOG_INT16: "<h",
               LOG_INT32: "<i", LOG_FLOAT: "<f", LOG_FP16: "<e"}

# param types (cflib ParamTocElement.types); flags in the high nibble
PARAM_INT8, PARAM_INT16, PARAM_INT32, PARAM_INT64 = 0x00, 0x01, 0x02, 0x03
PARAM_FP16, PARAM_FLOAT, PARAM_DOUBLE = 0x05, 0x06, 0x07
PARAM_UINT8, PARAM_UINT16, PARAM_UINT32, PARAM_UINT64 = 0x08, 0x09, 0x0A, 0x0B
PARAM_RONLY = 0x40
PARAM_FORMATS = {PARAM_INT8: "<b", PARAM_INT16: "<h", PARAM_INT32: "<i", PARAM_INT64: "<q", PARAM_FP16: "<e",
                 PARAM_FLOAT: "<f", PARAM_DOUBLE: "<d", PARAM_UINT8: "<B", PARAM_UINT16: "<H", PARAM_UINT32: "<L",
                 PARAM_UINT64: "<Q"}

LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128


@dataclass(frozen=True)
class Entry:
    group: str
    name: str
    type_byte: int  # the byte sent in the TOC item (type, and for params the access flags)

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"

    def item_bytes(self) -> bytes:
        return bytes((self.type_byte,)) + self.group.encode("ascii") + b"\0" + self.name.encode("ascii") + b"\0"


class Toc:
    """An ordered table of entries; ``index`` is the id cflib addresses them by."""

    def __init__(self, kind: str, entries: Sequence[Entry]):
        self.kind = kind  # "log" or "param": part of the CRC, so the two tables never share a cache file
        self.entries = tuple(entries)
        names = [e.full_name for e in self.entries]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate {kind} TOC entries")
        for e in self.entries:
            if 3 + len(e.item_bytes()) > 30:
                raise ValueError(f"{kind} TOC entry {e.full_name} too long for one CRTP packet")
        self._index = {n: i for i, n in enumerate(names)}
        self.crc = crc32(kind, self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def index(self, full_name: str) -> int:
        return self._index[full_name]

    def info_v2(self, with_limits: bool) -> bytes:
        """Reply to CMD_GET_INFO_V2: count, CRC and (log only) the block and op limits."""
        out = struct.pack("<BHI", CMD_GET_INFO_V2, len(self.entries), self.crc)
        if with_limits:
            out += bytes((LOG_MAX_BLOCKS, LOG_MAX_OPS))
        return out

    def item_v2(self, index: int) -> bytes:
        """Reply to CMD_GET_ITEM_V2 for ``index``; out of range the firmware answers the bare command."""
        if not 0 <= index < len(self.entries):
            return bytes((CMD_GET_ITEM_V2,))
        return struct.pack("<BH", CMD_GET_ITEM_V2, index) + self.entries[index].item_bytes()

    def answer(self, data: bytes) -> bytes | None:
        """The reply on the TOC channel to a request, or None for one that gets no answer."""
        if not data:
            return None
        cmd = data[0]
        if cmd == CMD_GET_INFO_V2:
            return self.info_v2(self.kind == "log")
        if cmd == CMD_GET_ITEM_V2 and len(data) >= 3:
            return self.item_v2(data[1] | data[2] << 8)
        if cmd == CMD_GET_INFO_V1:  # v1 is gone from current firmware: an empty table
            return bytes((CMD_GET_INFO_V1, 0, 0, 0, 0, 0))
        if cmd == CMD_GET_ITEM_V1:
            return bytes((CMD_GET_ITEM_V1,))
        return None


def crc32(kind: str, entries: Sequence[Entry]) -> int:
    h = zlib.crc32(kind.encode("ascii"))
    for e in entries:
        h = zlib.crc32(e.item_bytes(), h)
    return h & 0xFFFFFFFF
