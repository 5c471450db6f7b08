"""Process plumbing every nashteam role shares: stop signals, the readiness line, and the
binding of a supervised child to its supervisor."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager

from shared.errors import UsageError
from shared.wire.supervise import PARENT_ENV, PDEATHSIG_ENV, READY

__all__ = ["stop_event", "announce_ready", "bind_to_parent", "team_session", "protocol_version",
           "ProtocolMismatch", "Beater", "BEAT_S", "beat_lease"]

_PR_SET_PDEATHSIG = 1
_WATCH_S = 0.2  # how often the parent watch looks at the parent pid
_EXIT_GRACE_S = 5.0  # after the parent died, a clean stop may take this long
BEAT_S = 0.5  # a member's presence beats (shared.wire.auth.Presence) come this often


def bind_to_parent(environ=os.environ) -> int | None:
    """Die with the supervisor that started this process, whatever signal it got.

    Reads (and removes, so grandchildren do not inherit it) `NASHTEAM_PARENT_PID`. If it is
    set: exit at once if that supervisor is already gone; bind to the direct parent (the
    supervisor, or a script it started, such as deploy/host-sim.sh): on Linux ask for
    SIGTERM when it dies (prctl PR_SET_PDEATHSIG), and start a daemon thread that watches
    the parent pid: when it changes, SIGTERM to ourselves (the ordinary clean stop), and
    after 5 s more a hard exit. Returns the parent pid, or None when not supervised."""
    want = environ.pop(PARENT_ENV, None)
    pdeath = environ.pop(PDEATHSIG_ENV, "0") == "1"
    if not want or not want.isdigit():
        return None
    parent = os.getppid()  # the direct parent: the supervisor, or a script it ran (deploy/)
    if pdeath and sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the pid watch still works
    if os.getppid() != parent or not _exists(int(want)):  # died between our fork and now
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watch",
                     daemon=True).start()
    return parent


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_WATCH_S)
    try:
        os.kill(os.getpid(), signal.SIGTERM)
    finally:
        time.sleep(_EXIT_GRACE_S)
        os._exit(1)


def stop_event() -> threading.Event:
    """An Event set by SIGINT or SIGTERM; loops wait on it instead of sleeping.

    Also shortens the interpreter's thread switch interval: Zenoh hands samples over on
    its own Python threads, and the default 5 ms GIL hand-off dominated stage latency.
    """
    sys.setswitchinterval(0.0005)
    ev = threading.Event()

    def _handler(signum, frame):
        ev.set()

    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    return ev


def announce_ready(role: str, **info) -> None:
    """Print the READY line supervisors and tests wait for (after any warning kept back
    until the process was up: shared.wire.auth.take_warnings)."""
    from shared.wire.auth import take_warnings

    for w in take_warnings():
        print(w, file=sys.stderr, flush=True)
    extra = " ".join(f"{k}={v}" for k, v in info.items())
    print(f"{READY} {role} {extra}".rstrip(), flush=True)
    sys.stdout.flush()


def protocol_version() -> str:
    """What a member speaks: the message schema and the authentication protocol."""
    from shared.wire.auth import PROTOCOL
    from shared.wire.messages import SCHEMA

    return f"s{SCHEMA}a{PROTOCOL}"


class ProtocolMismatch(UsageError):
    """Members of the team already running speak another protocol version."""


@contextmanager
def team_session(z, role: str, ident: int | None = None):
    """A Zenoh session (shared.wire.transport.open_session) of a team member that first
    checks the protocol the members already there speak: if any speaks another version it
    refuses to join (ProtocolMismatch: one line, exit 2) instead of talking past them; else
    it declares its own version's token, for the members that come after it."""
    from shared.wire import keys
    from shared.wire.transport import open_session

    with open_session(z) as session:
        others = sorted({keys.parse_protocol(str(r.ok.key_expr))
                         for r in session.liveliness().get(keys.all_protocols(z.team),
                                                           timeout=2.0) if r.ok} - {None})
        mine = protocol_version()
        foreign = [(v, who) for v, who in others if v != mine]
        if foreign:
            v, who = foreign[0]
            raise ProtocolMismatch(
                f"refusing to join team {z.team!r}: {who} there speaks protocol {v}, this "
                f"nashteam speaks {mine}; run one nashteam version on every process")
        token = session.liveliness().declare_token(
            keys.protocol(z.team, mine, role, ident))
        try:
            yield session
        finally:
            token.undeclare()


def beat_lease(lease_ms: int | None) -> float:
    """Seconds without a beat after which a member whose token lives is taken for gone:
    well past Zenoh's own lease (which catches dead and frozen processes first), so only a
    token kept alive by someone else ends this way, and load never does."""
    from shared.wire.transport import DEFAULT_LEASE_MS

    return max(5.0, 2.5 * (lease_ms or DEFAULT_LEASE_MS) / 1000.0)


class Beater:
    """A member's presence beats (`shared.wire.messages.Beat`) on its own thread, every
    BEAT_S, tagged for `to`: a thread of their own, so a long plan or a paused world
    never silences a live member (a frozen process is Zenoh's lease to catch). `nonce` is
    its token proof's; without keys (no proof) a random one names this process."""

    def __init__(self, session, key: str, keyring, sender: str, nonce: str, to):
        import secrets

        from shared.wire.messages import Beat, encode

        nonce = nonce or secrets.token_hex(4)
        self._pub = session.declare_publisher(key)
        self._key, self._keys, self._to = key, keyring, tuple(to)
        self._beat = lambda seq: encode(Beat(sender, nonce, seq))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="beat", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq, told = 0, False
        while not self._stop.is_set():
            body = self._beat(seq)
            try:
                self._pub.put(body, attachment=self._keys.tag(self._key, body, self._to))
                seq += 1
            except Exception as e:  # say it once, keep beating: silence would evict us
                if not told and not self._stop.is_set():
                    told = True
                    print(f"warning: a presence beat failed ({type(e).__name__}: {e}); "
                          "retrying every beat", file=sys.stderr, flush=True)
            self._stop.wait(BEAT_S)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._pub.undeclare()
