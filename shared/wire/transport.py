"""The one place that builds Zenoh configs and opens sessions (an adapter at the edge).

Every process takes the same flags, with the meaning Zenoh's own tools give them:
`--mode`, `--connect`, `--listen`, `--zenoh-config FILE`, plus `--team` and `--lease-ms`.
Multicast scouting is off unless a config file turns it on (`scouting: {multicast:
{enabled: true}}`): endpoints are explicit. The lease is what a process announces to the
ones it links to: they declare it gone when nothing (data or keep-alive, sent every
lease/4) has arrived from it for that long. Deployments are in docs/deployment.md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import threading
from collections import deque
from dataclasses import dataclass, field

__all__ = ["ZenohArgs", "add_zenoh_args", "zenoh_args", "check_endpoint", "make_config", "open_session", "Inbox",
           "DEFAULT_LEASE_MS", "DEFAULT_ROUTER_PORT", "KEEP_ALIVE_DIVISOR", "file_enables_multicast",
           "check_keyexpr", "check_config_file", "SessionError", "MAX_MESSAGE_BYTES",
           "INBOX_MAX"]

DEFAULT_LEASE_MS = 2000
DEFAULT_ROUTER_PORT = 7447
KEEP_ALIVE_DIVISOR = 4  # a keep-alive every lease/4: three may be lost before the lease ends
# the largest message Zenoh reassembles for us (its default is 1 GiB): a stage input of the
# largest generated office is ~100 kB and decode() refuses anything over 1 MiB anyway
MAX_MESSAGE_BYTES = (1 << 20) + (64 << 10)


@dataclass(frozen=True, slots=True)
class ZenohArgs:
    """How a process joins the Zenoh network."""

    team: str = "default"
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    lease_ms: int = DEFAULT_LEASE_MS
    extra: dict = field(default_factory=dict)
    key_file: str | None = None  # this role's keys (shared.wire.auth); None: unauthenticated


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    """Add the common Zenoh flags to a subcommand's parser."""
    g = p.add_argument_group("zenoh")
    g.add_argument("--team", default="default", help="team name: the key prefix nashteam/<team>")
    g.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                   help="zenoh session mode (default: peer, or the config file's)")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="a Zenoh JSON5 config file; the flags above override it")
    g.add_argument("--lease-ms", type=int, default=None,
                   help=f"transport lease in ms announced to the others: how fast they declare "
                        f"this process gone when it hangs or its link dies "
                        f"(default {DEFAULT_LEASE_MS})")
    g.add_argument("--key-file", default=None, metavar="FILE",
                   help="this role's key file (nashteam keys; nashteam run makes its own): "
                        "every message is then authenticated; without it nothing is")


def zenoh_args(ns: argparse.Namespace) -> ZenohArgs:
    """The Zenoh flags of a parsed command line; UsageError names a bad one."""
    from shared.errors import UsageError
    from shared.wire.keys import check_id

    try:
        check_id(ns.team, "team")
        for flag, eps in (("--connect", ns.connect), ("--listen", ns.listen)):
            for ep in eps:
                check_endpoint(ep, flag)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if ns.lease_ms is not None and ns.lease_ms <= 0:
        raise UsageError(f"--lease-ms {ns.lease_ms}: give a positive number of milliseconds")
    if ns.zenoh_config:
        check_config_file(ns.zenoh_config)
    key_file = getattr(ns, "key_file", None)
    if key_file is not None and not os.path.isfile(key_file):
        raise UsageError(f"--key-file {key_file}: no such file")
    return ZenohArgs(team=ns.team, mode=ns.mode or ("peer" if not ns.zenoh_config else ""),
                     connect=tuple(ns.connect), listen=tuple(ns.listen),
                     config_file=ns.zenoh_config,
                     lease_ms=ns.lease_ms if ns.lease_ms is not None else
                     (DEFAULT_LEASE_MS if not ns.zenoh_config else 0), key_file=key_file)


_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def check_endpoint(ep: str, flag: str = "endpoint") -> str:
    """An endpoint `<protocol>/<host>:<port>` with a real port (and IPv4 octets <= 255).

    Zenoh itself accepts e.g. tcp/999.1.1.1:abc and then retries it forever; other
    protocols (unixsock-stream, ...) are passed through to Zenoh's own parser.
    """
    proto, sep, rest = ep.partition("/")
    if not sep or not proto or not rest:
        raise ValueError(f"{flag} {ep!r}: write an endpoint as <protocol>/<host>:<port>, "
                         f"e.g. tcp/127.0.0.1:7447")
    if proto not in _IP_PROTOCOLS:
        return ep
    addr = rest.split("?", 1)[0].split("#", 1)[0]
    host, colon, port = addr.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{flag} {ep!r}: the port must be a number in 0..65535, "
                         f"e.g. {proto}/127.0.0.1:7447")
    octets = host.split(".")
    if len(octets) == 4 and all(o.isdigit() for o in octets) and any(int(o) > 255 for o in octets):
        raise ValueError(f"{flag} {ep!r}: {host} is not an IPv4 address")
    return ep


def _zenoh_reason(e: Exception) -> str:
    """A Zenoh error's message on one line, without the Rust source location."""
    text = " ".join(str(e).split())
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", text).strip() or type(e).__name__


def check_config_file(path: str, flag: str = "--zenoh-config") -> None:
    """A Zenoh JSON5 config file that exists and that Zenoh accepts; UsageError otherwise."""
    import zenoh

    from shared.errors import UsageError

    if not os.path.isfile(path):
        raise UsageError(f"{flag} {path}: no such file")
    try:
        zenoh.Config.from_file(path)
    except zenoh.ZError as e:
        raise UsageError(f"{flag} {path}: not a valid Zenoh config: {_zenoh_reason(e)}") from None


def make_config(z: ZenohArgs):
    """A zenoh.Config from a file (if any) with the flags laid over it."""
    import zenoh

    c = zenoh.Config.from_file(z.config_file) if z.config_file else zenoh.Config()
    if not z.config_file or not file_enables_multicast(z.config_file):
        c.insert_json5("scouting/multicast/enabled", "false")
    if z.mode:
        c.insert_json5("mode", json.dumps(z.mode))
    if z.connect:
        c.insert_json5("connect/endpoints", json.dumps(list(z.connect)))
    if z.listen:
        c.insert_json5("listen/endpoints", json.dumps(list(z.listen)))
    elif not z.config_file and z.mode in ("peer", ""):
        # never listen on every interface by default
        c.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    c.insert_json5("transport/link/rx/max_message_size", json.dumps(MAX_MESSAGE_BYTES))
    if z.lease_ms:
        c.insert_json5("transport/link/tx/lease", json.dumps(z.lease_ms))
        c.insert_json5("transport/link/tx/keep_alive", json.dumps(KEEP_ALIVE_DIVISOR))
    for k, v in z.extra.items():
        c.insert_json5(k, json.dumps(v))
    return c


_COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)


def file_enables_multicast(path: str) -> bool:
    """Whether a JSON5 config file turns multicast scouting on.

    Zenoh's default is on; ours is off, so a file must say something about `multicast`
    for Zenoh's reading of it (`scouting/multicast/enabled`, defaults included) to count."""
    import zenoh

    try:
        with open(path, encoding="utf-8") as f:
            text = _COMMENT.sub("", f.read())
        if "multicast" not in text:
            return False
        return json.loads(zenoh.Config.from_file(path).get_json("scouting/multicast/enabled")) is True
    except (OSError, ValueError, zenoh.ZError):
        return False  # zenoh reports the unreadable or invalid file itself


def check_keyexpr(s: str):
    """`s` as a `zenoh.KeyExpr`; UsageError naming what is wrong when it is not valid."""
    import zenoh

    from shared.errors import UsageError

    try:
        return zenoh.KeyExpr(s)
    except Exception as e:  # zenoh.ZError
        why = str(e).split(" at /", 1)[0]
        raise UsageError(f"invalid key expression {s!r}: {why}") from None


_SESSION_ERROR: list[type] = []


def _session_error() -> type:
    """SessionError: a UsageError (one line, exit 2) that is also a zenoh.ZError."""
    if not _SESSION_ERROR:
        import zenoh

        from shared.errors import UsageError

        class SessionError(UsageError, zenoh.ZError):
            """The Zenoh session could not be opened (port taken, router unreachable, bad
            config); printed as one line by the command, exit 2."""

        _SESSION_ERROR.append(SessionError)
    return _SESSION_ERROR[0]


def __getattr__(name: str):
    if name == "SessionError":
        return _session_error()
    raise AttributeError(name)


def open_session(z: ZenohArgs):
    """Open a Zenoh session (close it: use it in a `with` block). A session that cannot
    be opened raises SessionError (a UsageError and a zenoh.ZError) naming why."""
    import zenoh

    try:
        return zenoh.open(make_config(z))
    except zenoh.ZError as e:
        raise _session_error()(f"cannot open the Zenoh session: {_zenoh_reason(e)}") from None


INBOX_MAX = 4096  # samples an Inbox holds before it drops the oldest


class Inbox:
    """Samples handed over by Zenoh callbacks, drained by one loop that sleeps until one
    arrives. The callbacks only append; all logic runs in the loop.

    Bounded: beyond `maxlen` samples the oldest is dropped and counted (`overflow`, by
    tag; with `drops`, a DropCounter, also as `inbox_overflow:<tag>`), so a flood can
    neither exhaust memory nor block Zenoh's threads."""

    def __init__(self, maxlen: int = INBOX_MAX, drops=None) -> None:
        self._q: deque = deque()
        self._max = maxlen
        self._drops = drops
        self._lock = threading.Lock()
        self.overflow: dict[str, int] = {}
        self._bell = threading.Event()

    def sink(self, tag: str, quiet=None):
        """A callback that files each sample under `tag`. `quiet(sample)` true: the
        sample alone cannot make the loop act (the first half of a pair that comes in
        order), so it waits for the next sample or `wait`'s timeout without a wake."""
        def put(sample) -> None:
            with self._lock:
                if len(self._q) >= self._max:
                    old, _ = self._q.popleft()
                    self.overflow[old] = self.overflow.get(old, 0) + 1
                    if self._drops is not None:
                        self._drops.drop(f"inbox_overflow:{old}")
                self._q.append((tag, sample))
            if quiet is None or not quiet(sample):
                self._bell.set()
        return put

    def wait(self, timeout: float) -> None:
        """Return when something is waiting, or after `timeout` seconds."""
        if not self._q:
            self._bell.wait(timeout)
        self._bell.clear()

    def drain(self):
        """Everything waiting now, oldest first: (tag, sample) pairs."""
        while True:
            with self._lock:
                if not self._q:
                    return
                item = self._q.popleft()
            yield item

    def try_recv(self):
        """The oldest waiting sample (without its tag), or None: a channel's interface."""
        with self._lock:
            return self._q.popleft()[1] if self._q else None
