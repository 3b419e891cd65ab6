"""Crazyflie link URIs, checked at config time: ``radio://0/80/2M/E7E7E7E701`` and ``udp://HOST:PORT``.

cflib accepts more (usb://, serial://, tcp://): the driver takes the two that reach a flying
Crazyflie (the Crazyradio) or an emulated one (the emulator, Bitcraze's firmware SITL).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hail.errors import ConfigError

FORMS = "radio://INDEX/CHANNEL/DATARATE[/ADDRESS] (e.g. radio://0/80/2M/E7E7E7E701) or udp://HOST:PORT"
DATARATES = ("250K", "1M", "2M")
_RADIO = re.compile(r"^radio://(\d+)/(\d+)(?:/(250K|1M|2M)(?:/([0-9A-Fa-f]{10}))?)?/?$")
_UDP = re.compile(r"^udp://([A-Za-z0-9.\-]+):(\d{1,5})$")
DEFAULT_RADIO_ADDRESS = "E7E7E7E7E7"


@dataclass(frozen=True)
class CrazyflieUri:
    """A checked URI: ``uri`` is what cflib is given; the parts say where it goes."""

    uri: str
    scheme: str  # "radio" or "udp"
    host: str | None = None  # udp
    port: int | None = None  # udp
    radio_index: int | None = None  # radio: which Crazyradio (0: the first)
    channel: int | None = None  # radio: 0..125
    datarate: str | None = None  # radio: 250K, 1M, 2M
    radio_address: str | None = None  # radio: 10 hex digits

    @property
    def is_udp(self) -> bool:
        return self.scheme == "udp"

    def __str__(self) -> str:
        return self.uri


def parse_address(address: str | None) -> CrazyflieUri:
    """The configured address as a ``CrazyflieUri``; ``ConfigError`` (path ``address``) names the forms."""
    if not address or not isinstance(address, str):
        raise ConfigError("address", "a crazyflie vehicle needs an address", address, FORMS)
    address = address.strip()
    m = _UDP.match(address)
    if m is not None:
        port = int(m.group(2))
        if not 0 < port <= 65535:
            raise ConfigError("address", f"UDP port out of range in '{address}'", address, FORMS)
        return CrazyflieUri(address, "udp", host=m.group(1), port=port)
    m = _RADIO.match(address)
    if m is not None:
        index, channel = int(m.group(1)), int(m.group(2))
        if channel > 125:
            raise ConfigError("address", f"radio channel {channel} out of range 0..125 in '{address}'",
                              address, FORMS)
        datarate = m.group(3) or "2M"
        radio_address = (m.group(4) or DEFAULT_RADIO_ADDRESS).upper()
        uri = f"radio://{index}/{channel}/{datarate}/{radio_address}"
        return CrazyflieUri(uri, "radio", radio_index=index, channel=channel, datarate=datarate,
                            radio_address=radio_address)
    scheme = address.partition("://")[0] if "://" in address else ""
    if scheme in ("usb", "serial", "tcp", "prrt"):
        raise ConfigError("address", f"'{scheme}://' links are not supported by the crazyflie driver",
                          address, FORMS)
    raise ConfigError("address", f"malformed Crazyflie URI '{address}'", address, FORMS)
