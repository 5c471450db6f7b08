"""Length + CRC32 framed msgpack: the one file format under recordings and the stage log.

    frame   := length:u32 big-endian | crc32(payload):u32 big-endian | payload
    payload := msgpack

Frames are appended whole, so a file written by a killed process ends, at worst, in one
torn frame; readers stop at the first frame that is truncated or corrupt and say why.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO, Iterator

import msgpack

__all__ = ["HEADER", "pack", "Frames"]

HEADER = struct.Struct(">II")


def pack(obj) -> bytes:
    """One frame holding `obj`."""
    data = msgpack.packb(obj, use_bin_type=True)
    return HEADER.pack(len(data), zlib.crc32(data)) + data


class Frames:
    """The frames of a stream, in order, up to the first bad one.

    Iterating yields each decoded payload; afterwards `problem` says why the read stopped
    early ("" at a clean end) and `good_bytes` is the length of the valid prefix.
    """

    def __init__(self, f: BinaryIO, max_len: int):
        self._f = f
        self._max = max_len
        self.good_bytes = 0
        self.problem = ""

    def __iter__(self) -> Iterator[object]:
        while True:
            head = self._f.read(HEADER.size)
            if not head:
                return
            if len(head) < HEADER.size:
                return self._stop("truncated frame header")
            n, crc = HEADER.unpack(head)
            if n > self._max:
                return self._stop(f"implausible frame length {n}")
            data = self._f.read(n)
            if len(data) < n:
                return self._stop(f"truncated frame ({len(data)} of {n} bytes)")
            if zlib.crc32(data) != crc:
                return self._stop("frame checksum mismatch")
            try:
                obj = msgpack.unpackb(data, raw=False, strict_map_key=False)
            except Exception as e:  # msgpack raises several unrelated types
                return self._stop(f"frame is not msgpack ({type(e).__name__})")
            self.good_bytes += HEADER.size + n
            yield obj

    def _stop(self, why: str) -> None:
        self.problem = f"{why} at byte {self.good_bytes}"
