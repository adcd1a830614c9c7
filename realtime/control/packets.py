"""A bounded OSC 1.0 datagram reader: one datagram -> its messages, or one error.

python-osc's bundle parser trusts the element sizes (an element of size -4 makes it loop
without advancing), so bundles are split here, with every size checked before use, and
only single messages are handed to python-osc's ``OscMessage``. Work per datagram is
bounded: at most :data:`MAX_DEPTH` nested bundles, :data:`MAX_MESSAGES` messages, and an
address of at most :data:`MAX_ADDRESS` characters.
"""

from __future__ import annotations

import struct
from typing import Any

BUNDLE_PREFIX = b"#bundle\x00"
MAX_DEPTH = 4  #: nested bundles
MAX_MESSAGES = 64  #: messages in one datagram (bundles included)
MAX_ADDRESS = 256  #: characters of an address pattern
MAX_DATAGRAM = 65_507  #: the largest UDP payload


class PacketError(ValueError):
    """A datagram that is not a well-formed OSC packet within the bounds; ``str`` says
    why (short)."""


def _split_bundle(data: bytes, depth: int, out: list[bytes]) -> None:
    if depth > MAX_DEPTH:
        raise PacketError(f"bundles nested deeper than {MAX_DEPTH}")
    if len(data) < 16:
        raise PacketError("bundle shorter than its header")
    i, n = 16, len(data)
    while i < n:
        if n - i < 4:
            raise PacketError("truncated bundle element size")
        (size,) = struct.unpack_from(">i", data, i)
        i += 4
        if size <= 0 or size % 4 or size > n - i:
            raise PacketError(f"bundle element size {size} (at byte {i - 4} of {n})")
        elem = data[i : i + size]
        i += size
        if elem.startswith(BUNDLE_PREFIX):
            _split_bundle(elem, depth + 1, out)
        else:
            out.append(elem)
        if len(out) > MAX_MESSAGES:
            raise PacketError(f"more than {MAX_MESSAGES} messages in one datagram")


def split_datagram(data: bytes) -> list[bytes]:
    """The message packets of one datagram (a bundle is unpacked, nested ones too).
    Raises :class:`PacketError`."""
    if not data:
        raise PacketError("empty datagram")
    if len(data) > MAX_DATAGRAM or len(data) % 4:
        raise PacketError(f"datagram of {len(data)} bytes (not a multiple of 4)")
    if data.startswith(BUNDLE_PREFIX):
        out: list[bytes] = []
        _split_bundle(data, 1, out)
        return out
    return [data]


def parse_message(packet: bytes) -> tuple[str, list[Any]]:
    """(address pattern, arguments) of one OSC message packet. Raises PacketError."""
    from pythonosc.osc_message import OscMessage

    if not packet.startswith(b"/"):
        raise PacketError("message address does not start with '/'")
    end = packet.find(b"\x00", 0, MAX_ADDRESS + 1)
    if end < 0:
        raise PacketError(f"address longer than {MAX_ADDRESS} bytes")
    try:
        m = OscMessage(packet)
        return str(m.address), list(m.params)
    except Exception as e:  # noqa: BLE001 - any parse failure of python-osc
        raise PacketError(f"malformed message ({type(e).__name__})") from None
