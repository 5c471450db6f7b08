"""`nashteam router`: a Zenoh router from the Python package (no zenohd needed).

Processes on other hosts reach each other through it as clients (`--mode client
--connect tcp/<router>:7447`); peers behind a router would not receive each other's data.
It listens on `tcp/127.0.0.1:7447` unless told otherwise (`--listen`, or the config
file's `listen`), multicast scouting is off unless the config file turns it on, and it
prints `READY router ...` once open, then one `LINK +`/`LINK -` line per link that opens
or closes (with the remote's zid, address and authenticated user or certificate name).
SIGINT or SIGTERM closes it; the exit status is then 0.
"""

from __future__ import annotations

import argparse
import json

from shared.errors import UsageError
from shared.wire.transport import DEFAULT_LEASE_MS, DEFAULT_ROUTER_PORT, ZenohArgs, make_config

__all__ = ["configure", "run", "DEFAULT_LISTEN"]

DEFAULT_LISTEN = f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default: the config file's, "
                        f"else {DEFAULT_LISTEN}); e.g. tcp/0.0.0.0:7447, tls/10.0.0.1:7447")
    p.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="another router to connect to (repeatable)")
    p.add_argument("--config", "--zenoh-config", dest="config", default=None, metavar="FILE",
                   help="a Zenoh JSON5 config (auth, access control, TLS); flags override it")
    p.add_argument("--lease-ms", type=int, default=None,
                   help=f"lease the router announces: its clients drop it after this long "
                        f"without a word from it (it drops a client after the client's own "
                        f"lease); default: the config file's, else {DEFAULT_LEASE_MS}")
    p.add_argument("--quiet", action="store_true", help="no LINK lines")


def _describe(link) -> str:
    auth = link.auth_identifier
    return (f"zid={link.zid} src={link.src} dst={link.dst}"
            + (f" auth={auth}" if auth else ""))


def run(args: argparse.Namespace) -> int:
    import zenoh
    from zenoh.handlers import FifoChannel

    from shared.wire.runtime import announce_ready, stop_event

    if args.lease_ms is not None and args.lease_ms <= 0:
        raise UsageError(f"--lease-ms must be positive, not {args.lease_ms}")
    lease = args.lease_ms if args.lease_ms is not None else (0 if args.config else DEFAULT_LEASE_MS)
    z = ZenohArgs(mode="router", connect=tuple(args.connect), listen=tuple(args.listen),
                  config_file=args.config, lease_ms=lease)
    try:
        conf = make_config(z)
        # a file that does not set listen keeps Zenoh's default (every interface): not ours
        if not args.listen and conf.get_json("listen/endpoints") == \
                zenoh.Config().get_json("listen/endpoints"):
            conf.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN]))
        listen = json.loads(conf.get_json("listen/endpoints"))
        if isinstance(listen, dict):  # per-mode form {router: [...], peer: [...]}
            listen = listen.get("router", [])
        stop = stop_event()
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        raise UsageError(f"cannot open the router ({args.config or 'no config file'}): {e}") from None
    with session:
        links = session.info.declare_link_events_listener(FifoChannel(1024))
        multicast = json.loads(conf.get_json("scouting/multicast/enabled"))
        acl = json.loads(conf.get_json("access_control/enabled") or "false")
        announce_ready("router", zid=str(session.zid()), listen=",".join(listen),
                       lease_ms=json.loads(conf.get_json("transport/link/tx/lease")),
                       acl=int(bool(acl)), multicast=int(bool(multicast)))
        try:
            while not stop.wait(0.1):
                while (ev := links.try_recv()) is not None:
                    if not args.quiet:
                        sign = "+" if ev.kind == zenoh.SampleKind.PUT else "-"
                        print(f"LINK {sign} {_describe(ev.link)}", flush=True)
        finally:
            links.undeclare()
    return 0
