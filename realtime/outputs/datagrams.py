"""OSC bundles at network size, encoded by filling numbers into fixed places.

**Network size.** A UDP datagram larger than one Ethernet frame (1,500 bytes less the IP
and UDP headers) travels as IP fragments, and one lost fragment loses the whole datagram
(Wi-Fi). Every datagram the OSC and VMC sinks send is therefore at most
:data:`MAX_DATAGRAM_BYTES`: the messages of one frame are packed, in order, into as many
bundles as it takes (a receiver keeps the last value per address / bone, so a frame in
several bundles is the same frame).

**Fixed places.** The messages of a pose frame have the same layout every frame: only
their numbers change. :class:`PackedBundles` lays the bundles out once (the constant
bytes: ``#bundle``, time tags, sizes, addresses, type tags, strings) and records where
each number goes; a frame is then one vectorised write of all its numbers (big-endian
float32 / int32, the OSC 1.0 encodings) and one copy out per datagram.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.errors import ParameterError

#: the largest datagram we send (bytes): one Ethernet frame with room for IP/UDP headers
MAX_DATAGRAM_BYTES = 1400

#: ``#bundle`` + a time tag
BUNDLE_HEAD_BYTES = 16


@dataclass(frozen=True)
class SlottedMessage:
    """An OSC message whose trailing arguments are numbers filled per frame.

    ``head``: the bytes before the numbers (address, type tags, leading constant
    arguments); ``tags``: one ``i`` (int32) or ``f`` (float32) per number. The numbers
    follow ``head`` directly, so ``len(head)`` must be a multiple of 4 (every OSC field is).
    """

    head: bytes
    tags: str = ""

    @property
    def size(self) -> int:
        return len(self.head) + 4 * len(self.tags)


def bundle_head(timetag: int = 1) -> bytes:
    """``#bundle\\0`` and the 64-bit time tag (1 = immediately)."""
    return b"#bundle\x00" + struct.pack(">Q", timetag)


class PackedBundles:
    """The datagrams of one frame, laid out once and filled per frame.

    Parameters
    ----------
    messages : the frame's messages in order; the frame's numbers are their slots in
        this order (:meth:`fill` takes them as one vector)
    repeat : indices of messages repeated at the start of every bundle after the first
        (e.g. the VMC time ``/VMC/Ext/T``, so each bundle says which frame it belongs to)
    limit : largest datagram in bytes
    """

    def __init__(
        self,
        messages: Sequence[SlottedMessage],
        *,
        repeat: Sequence[int] = (),
        limit: int = MAX_DATAGRAM_BYTES,
    ) -> None:
        for m in messages:
            if len(m.head) % 4 or m.tags.strip("if"):
                raise ParameterError("SlottedMessage: head must be 4-byte aligned, tags i/f only")
        first = np.cumsum([0] + [len(m.tags) for m in messages])
        groups = self._pack(messages, list(repeat), limit)
        buf, spans = bytearray(), []
        f_pos, f_src, i_pos, i_src = [], [], [], []
        for group in groups:
            start = len(buf)
            buf += bundle_head()
            for k in group:
                m = messages[k]
                buf += struct.pack(">i", m.size) + m.head
                for n, tag in enumerate(m.tags):
                    (i_pos if tag == "i" else f_pos).append(len(buf) // 4)
                    (i_src if tag == "i" else f_src).append(first[k] + n)
                    buf += b"\x00\x00\x00\x00"
            spans.append((start, len(buf)))
        self.n_values = int(first[-1])
        self.spans = spans
        self._buf = np.frombuffer(bytes(buf), dtype=np.uint8).copy()
        self._f4 = self._buf.view(">f4")
        self._i4 = self._buf.view(">i4")
        self._f_pos, self._f_src = np.asarray(f_pos, np.intp), np.asarray(f_src, np.intp)
        self._i_pos, self._i_src = np.asarray(i_pos, np.intp), np.asarray(i_src, np.intp)

    @staticmethod
    def _pack(messages: Sequence[SlottedMessage], repeat: list[int], limit: int) -> list[list[int]]:
        """Greedy: messages in order into bundles of at most ``limit`` bytes."""
        lead = sum(4 + messages[k].size for k in repeat)
        groups: list[list[int]] = []
        cur: list[int] = []
        size = BUNDLE_HEAD_BYTES
        for k, m in enumerate(messages):
            need = 4 + m.size
            if BUNDLE_HEAD_BYTES + lead + need > limit:
                raise ParameterError(
                    f"OSC message of {m.size} bytes cannot fit a {limit}-byte datagram"
                )
            if cur and size + need > limit:
                groups.append(cur)
                cur = [r for r in repeat if r < k]
                size = BUNDLE_HEAD_BYTES + sum(4 + messages[r].size for r in cur)
            cur.append(k)
            size += need
        if cur:
            groups.append(cur)
        return groups

    @property
    def n_datagrams(self) -> int:
        return len(self.spans)

    @property
    def sizes(self) -> list[int]:
        """Bytes of each datagram."""
        return [b - a for a, b in self.spans]

    def fill(self, values: np.ndarray) -> list[bytes]:
        """The datagrams with ``values`` (``n_values`` numbers, in slot order) written in."""
        v = np.asarray(values, float).reshape(-1)
        if v.size != self.n_values:
            raise ParameterError(f"PackedBundles.fill: {v.size} values for {self.n_values} slots")
        self._f4[self._f_pos] = v[self._f_src]
        if self._i_pos.size:
            self._i4[self._i_pos] = np.rint(v[self._i_src])
        raw = self._buf.tobytes()
        return [raw[a:b] for a, b in self.spans]
