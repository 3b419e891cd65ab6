"""CRTP packets as cflib's UDP driver frames them: one packet per datagram, no checksum.

Byte 0 is the header: port in the high nibble, channel in the low two bits, bits 2-3
set (cflib sets them for the legacy bootloader and ignores them on receipt). The
payload follows, at most 30 bytes. A lone ``0xFF`` header is the null packet cflib's
scan sends as a probe.
"""

from __future__ import annotations

from typing import NamedTuple

MAX_DATA = 30  # CRTP_MAX_DATA_SIZE

# ports (cflib.crtp.crtpstack.CRTPPort)
CONSOLE = 0x0
PARAM = 0x2
COMMANDER = 0x3
MEM = 0x4
LOGGING = 0x5
LOCALIZATION = 0x6
COMMANDER_GENERIC = 0x7
SETPOINT_HL = 0x8
SUPERVISOR = 0x9
PLATFORM = 0xD
LINKCTRL = 0xF

NULL_HEADER = 0xFF


class Packet(NamedTuple):
    port: int
    channel: int
    data: bytes = b""

    def encode(self) -> bytes:
        if len(self.data) > MAX_DATA:
            raise ValueError(f"CRTP payload of {len(self.data)} bytes exceeds {MAX_DATA}")
        return bytes((header(self.port, self.channel),)) + bytes(self.data)


def header(port: int, channel: int) -> int:
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def decode(datagram: bytes) -> Packet | None:
    """The packet in one datagram; None for an empty one. Bits 2-3 of the header are ignored."""
    if not datagram:
        return None
    h = datagram[0]
    return Packet((h >> 4) & 0x0F, h & 0x03, bytes(datagram[1:]))


def is_null(datagram: bytes) -> bool:
    return len(datagram) == 1 and datagram[0] == NULL_HEADER
