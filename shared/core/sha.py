"""SHA-256 and HMAC-SHA-256 without OpenSSL (issue 18: light agents).

`hashlib` and `hmac` load OpenSSL's libcrypto (about 3.6 MiB of an agent's resident
memory) for one hash function; CPython's own `_sha256` computes the same digests. The
HMAC is RFC 2104 over it, equal to `hmac.digest(key, msg, "sha256")` bit for bit
(tests/unit/test_light.py). Falls back to hashlib where `_sha256` is missing.
"""

from __future__ import annotations

from functools import lru_cache

try:
    from _sha256 import sha256
except ImportError:  # another Python: the same function through OpenSSL
    from hashlib import sha256

from _operator import _compare_digest as compare_digest  # what hmac.compare_digest is

__all__ = ["sha256", "hmac_sha256", "compare_digest"]

_BLOCK = 64  # SHA-256's block size in bytes
_IPAD = bytes(x ^ 0x36 for x in range(256))
_OPAD = bytes(x ^ 0x5C for x in range(256))


@lru_cache(maxsize=1024)
def _pads(key: bytes):
    """The inner and outer hash states after the key's padded block."""
    if len(key) > _BLOCK:
        key = sha256(key).digest()
    key = key.ljust(_BLOCK, b"\0")
    return sha256(key.translate(_IPAD)), sha256(key.translate(_OPAD))


def hmac_sha256(key: bytes, msg: bytes) -> bytes:
    """HMAC-SHA-256 of `msg` under `key` (32 bytes)."""
    inner, outer = _pads(bytes(key))
    inner, outer = inner.copy(), outer.copy()
    inner.update(msg)
    outer.update(inner.digest())
    return outer.digest()
