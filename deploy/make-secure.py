#!/usr/bin/env python3
"""Write the secure deployment of one team: a router config with usrpwd authentication and
an access-control list, its users file, and one client config per role.

    deploy/make-secure.py --out DIR [--team default] [--robots 3 | --robots 1,2,5]
                          [--router tcp/10.0.0.1:7447] [--listen tcp/0.0.0.0:7447]
                          [--tls CERT_DIR] [--lease-ms 1000]

DIR gets (JSON, which is JSON5):
    router.json5       mode router, listen, users file, ACL (default deny)
    users.txt          user:password lines (mode 0600; random passwords)
    worldsim.json5 coordinator.json5 agent-<id>.json5 operator.json5 observer.json5
                       mode client, connect to the router, that role's credentials
The ACL lets, on nashteam/<team>/...:
    worldsim     publish world/**, serve world/state, token alive/worldsim (and proto/*/worldsim)
    coordinator  publish stage, end and beat/coordinator, serve state, token alive/coordinator
    agent <id>   publish agent/<id>/** and world/robot/<id>/cmd, serve agent/<id>/state,
                 token alive/agent/<id>
    operator     publish world/control/** (doors, pause)
    observer     nothing but reading
and every role above subscribe to, query and receive anything under nashteam/<team>/**.
Anyone else: no connection without a password; an unknown user is allowed nothing.
With --tls (a folder made by deploy/make-certs.sh), the router listens on tls/ with its
certificate and every client checks it against the folder's ca.pem.
Needs only the Python standard library.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import sys
from pathlib import Path

ID = re.compile(r"[a-z0-9_-]{1,64}")
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
READ_MESSAGES = ["declare_subscriber", "query", "liveliness_query",
                 "declare_liveliness_subscriber"]


def _rule(rid: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": keys}


def access_control(team: str, robots: list[str]) -> dict:
    """The router's ACL for one team (default deny)."""
    root = f"nashteam/{team}"
    rules = [
        _rule("team-receive", "egress", ALL_MESSAGES, [f"{root}/**"]),
        _rule("team-read", "ingress", READ_MESSAGES, [f"{root}/**"]),
        _rule("worldsim-write", "ingress", ["put", "delete"], [f"{root}/world/**"]),
        _rule("worldsim-serve", "ingress", ["declare_queryable", "reply"], [f"{root}/world/state"]),
        _rule("worldsim-token", "ingress", ["liveliness_token"], [f"{root}/alive/worldsim", f"{root}/alive/worldsim/*", f"{root}/proto/*/worldsim"]),
        _rule("coordinator-write", "ingress", ["put", "delete"], [f"{root}/stage", f"{root}/end", f"{root}/beat/coordinator"]),
        _rule("coordinator-serve", "ingress", ["declare_queryable", "reply"], [f"{root}/state"]),
        _rule("coordinator-token", "ingress", ["liveliness_token"], [f"{root}/alive/coordinator", f"{root}/alive/coordinator/*", f"{root}/proto/*/coordinator"]),
        _rule("operator-write", "ingress", ["put"], [f"{root}/world/control/**"]),
    ]
    subjects = [{"id": role, "usernames": [role]}
                for role in ("worldsim", "coordinator", "operator", "observer")]
    policies = [
        {"id": "worldsim", "subjects": ["worldsim"],
         "rules": ["team-receive", "team-read", "worldsim-write", "worldsim-serve",
                   "worldsim-token"]},
        {"id": "coordinator", "subjects": ["coordinator"],
         "rules": ["team-receive", "team-read", "coordinator-write", "coordinator-serve",
                   "coordinator-token"]},
        {"id": "operator", "subjects": ["operator"],
         "rules": ["team-receive", "team-read", "operator-write"]},
        {"id": "observer", "subjects": ["observer"], "rules": ["team-receive", "team-read"]},
    ]
    for r in robots:
        rules += [
            _rule(f"agent-{r}-write", "ingress", ["put", "delete"],
                  [f"{root}/agent/{r}/**", f"{root}/world/robot/{r}/cmd"]),
            _rule(f"agent-{r}-serve", "ingress", ["declare_queryable", "reply"],
                  [f"{root}/agent/{r}/state"]),
            _rule(f"agent-{r}-token", "ingress", ["liveliness_token"], [f"{root}/alive/agent/{r}", f"{root}/alive/agent/{r}/*", f"{root}/proto/*/agent/{r}"]),
        ]
        subjects.append({"id": f"agent-{r}", "usernames": [f"agent-{r}"]})
        policies.append({"id": f"agent-{r}", "subjects": [f"agent-{r}"],
                         "rules": ["team-receive", "team-read", f"agent-{r}-write",
                                   f"agent-{r}-serve", f"agent-{r}-token"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _common(lease_ms: int) -> dict:
    return {"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"link": {"tx": {"lease": lease_ms, "keep_alive": 4}}}}


def _tls(cert_dir: Path | None, listener: bool) -> dict:
    if cert_dir is None:
        return {}
    tls = {"root_ca_certificate": str(cert_dir / "ca.pem")}
    if listener:
        tls |= {"listen_certificate": str(cert_dir / "router.pem"),
                "listen_private_key": str(cert_dir / "router.key")}
    return tls


def write(out: Path, team: str, robots: list[str], router: str, listen: list[str],
          cert_dir: Path | None, lease_ms: int) -> list[Path]:
    """Write every file into `out`; return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    users = ["worldsim", "coordinator", "operator", "observer"] + [f"agent-{r}" for r in robots]
    passwords = {u: secrets.token_urlsafe(18) for u in users}
    users_file = out / "users.txt"
    fd = os.open(users_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.writelines(f"{u}:{p}\n" for u, p in passwords.items())
    written = [users_file]
    rconf = _common(lease_ms) | {"mode": "router", "listen": {"endpoints": listen},
                                 "access_control": access_control(team, robots)}
    rconf["transport"]["auth"] = {"usrpwd": {"dictionary_file": str(users_file)}}
    if cert_dir is not None:
        rconf["transport"]["link"]["tls"] = _tls(cert_dir, listener=True)
    written.append(_dump(out / "router.json5", rconf, f"router of team {team}"))
    for u in users:
        conf = _common(lease_ms) | {"mode": "client", "connect": {"endpoints": [router]}}
        conf["transport"]["auth"] = {"usrpwd": {"user": u, "password": passwords[u]}}
        if cert_dir is not None:
            conf["transport"]["link"]["tls"] = _tls(cert_dir, listener=False)
        written.append(_dump(out / f"{u}.json5", conf, f"{u} of team {team}", secret=True))
    return written


def _dump(path: Path, conf: dict, what: str, secret: bool = False) -> Path:
    text = f"// Zenoh config: {what} (written by deploy/make-secure.py)\n" \
           + json.dumps(conf, indent=2) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def _robots(s: str) -> list[str]:
    ids = [str(i) for i in range(1, int(s) + 1)] if s.isdigit() else s.split(",")
    bad = [i for i in ids if not ID.fullmatch(i)]
    if bad or not ids:
        raise argparse.ArgumentTypeError(f"robot ids must be [a-z0-9_-]: {bad or s!r}")
    return ids


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n".join(__doc__.splitlines()[2:]))
    ap.add_argument("--out", required=True, type=Path, help="folder to write into")
    ap.add_argument("--team", default="default")
    ap.add_argument("--robots", type=_robots, default=_robots("3"),
                    help="N (ids 1..N) or a comma list of ids (default 3)")
    ap.add_argument("--router", default=None, metavar="ENDPOINT",
                    help="where clients connect (default tcp/127.0.0.1:7447, tls/localhost:7447 "
                         "with --tls)")
    ap.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                    help="router listen endpoint (repeatable; default: the --router endpoint)")
    ap.add_argument("--tls", type=Path, default=None, metavar="CERT_DIR",
                    help="folder with ca.pem, router.pem, router.key (deploy/make-certs.sh)")
    ap.add_argument("--lease-ms", type=int, default=1000)
    a = ap.parse_args(argv)
    if not ID.fullmatch(a.team):
        ap.error(f"--team {a.team!r} must be [a-z0-9_-]")
    if a.lease_ms <= 0:
        ap.error("--lease-ms must be positive")
    cert_dir = a.tls.resolve() if a.tls else None
    if cert_dir is not None:
        missing = [n for n in ("ca.pem", "router.pem", "router.key") if not (cert_dir / n).is_file()]
        if missing:
            ap.error(f"--tls {a.tls}: missing {', '.join(missing)} (make them with deploy/make-certs.sh)")
    router = a.router or ("tls/localhost:7447" if cert_dir else "tcp/127.0.0.1:7447")
    if cert_dir is not None and not router.startswith("tls/"):
        ap.error(f"--tls needs a tls/ router endpoint, not {router}")
    listen = a.listen or [router]
    for p in write(a.out.resolve(), a.team, a.robots, router, listen, cert_dir, a.lease_ms):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
