"""Several hosts on this machine: Linux network namespaces joined by veth pairs to a
bridge (a LAN 10.77.0.0/24 of its own; the host's own network is not touched).

    sim   10.77.0.1    router, worldsim, coordinator
    h1    10.77.0.11   agent 1
    h2    10.77.0.12   agents 2 and 3

Every process runs under `ip netns exec`, a client of the router at 10.77.0.1, with a
1000 ms lease; nothing else is reachable from a namespace. Needs root and iproute2
(skipped with the reason otherwise). Namespaces and processes are removed on every path.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from shared.wire.supervise import Supervisor
from tests.e2e.test_router import assert_complete, finish, start_router, start_team

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
SUBNET = "10.77.0"
HOSTS = {"sim": f"{SUBNET}.1", "h1": f"{SUBNET}.11", "h2": f"{SUBNET}.12"}
ROUTER = f"{SUBNET}.1:7447"
LEASE_MS = 1000


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


def _why_not() -> str | None:
    if sys.platform != "linux":
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to create network namespaces and veth pairs"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed (apt-get install iproute2)"
    probe = f"ntprobe{os.getpid()}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"cannot create a network namespace here: {r.stderr.strip()}"
    try:
        r = _ip("-n", probe, "link", "add", "br0", "type", "bridge", check=False)
        if r.returncode != 0:
            return f"cannot create a bridge in a namespace: {r.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


_REASON = _why_not()
pytestmark = pytest.mark.skipif(_REASON is not None, reason=_REASON or "")


@dataclass
class Lan:
    """The namespaces of one test: ns[host] is its namespace, dev[host] its LAN interface."""

    ns: dict[str, str]
    dev: dict[str, str]

    def wrap(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host]]

    def link(self, host: str, state: str) -> None:
        _ip("-n", self.ns[host], "link", "set", self.dev[host], state)


@pytest.fixture
def lan():
    tag = f"{os.getpid() % 100000}"
    sw = f"ntmh{tag}-sw"
    ns = {h: f"ntmh{tag}-{h}" for h in HOSTS}
    dev = {h: "lan0" for h in HOSTS}
    made: list[str] = []
    try:
        for name in [sw, *ns.values()]:
            _ip("netns", "add", name)
            made.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", sw, "link", "add", "br0", "type", "bridge")
        _ip("-n", sw, "link", "set", "br0", "up")
        for h, addr in HOSTS.items():
            port = f"p{tag}{h}"[:15]
            _ip("link", "add", f"v{tag}{h}"[:15], "netns", ns[h], "type", "veth",
                "peer", "name", port, "netns", sw)
            _ip("-n", ns[h], "link", "set", f"v{tag}{h}"[:15], "name", dev[h])
            _ip("-n", ns[h], "addr", "add", f"{addr}/24", "dev", dev[h])
            _ip("-n", ns[h], "link", "set", dev[h], "up")
            _ip("-n", sw, "link", "set", port, "master", "br0")
            _ip("-n", sw, "link", "set", port, "up")
        yield Lan(ns, dev)
    finally:
        for name in reversed(made):
            # anything of ours still inside (the supervisor has normally reaped all)
            pids = _ip("netns", "pids", name, check=False).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), 9)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", name, check=False)


def _hosts_of(role: str) -> str:
    if role in ("worldsim", "coordinator"):
        return "sim"
    return "h1" if role == "agent-1" else "h2"


def _link_sources(router_lines: list[str]) -> set[str]:
    """The addresses the router saw links come from (LINK + ... dst=tcp/ADDR:PORT)."""
    return {m.group(1) for x in router_lines if x.startswith("LINK +")
            for m in [re.search(r"dst=\w+/([\d.]+):", x)] if m}


def _run(lan: Lan, tmp: Path, *, router_args: list[str], flags, cut: str | None) -> dict:
    """Router + team across the namespaces; optionally cut host `cut` after stage 1."""
    tmp.mkdir(parents=True, exist_ok=True)
    with Supervisor(cwd=tmp, log_dir=tmp / "logs") as sup:
        router = start_router(sup, *router_args, wrap=lan.wrap("sim"))
        co = start_team(sup, tmp, team="lan", flags=flags,
                        wrap=lambda role: lan.wrap(_hosts_of(role)))
        t_cut = None
        if cut:
            co.wait_line(lambda s: s.startswith("STAGE"), 60)
            lan.link(cut, "down")
            t_cut = time.monotonic()
            leave = co.wait_line(lambda s: s.startswith("STAGE") and "reason=leave" in s, 60)
            print(f"host {cut} cut: the coordinator's leave stage after "
                  f"{time.monotonic() - t_cut:.2f} s (lease {LEASE_MS} ms): {leave}")
        summary = finish(co, tmp, "lan", timeout=150)
        if t_cut is not None:
            print(f"completed {time.monotonic() - t_cut:.1f} s after the cut")
        codes = sup.stop_all()
    cut_roles = {"agent-1"} if cut == "h1" else set()
    bad = {n: c for n, c in codes.items() if c != 0 and n not in cut_roles}
    assert not bad, (bad, {c.name: c.lines[-8:] for c in sup.children if c.name in bad})
    # the agents reached the router from their own hosts' addresses
    assert _link_sources(router.lines) >= {HOSTS["h1"], HOSTS["h2"]}, router.lines
    return summary


@pytest.mark.timeout(200)
def test_paper_scenario_across_namespaces_then_an_agent_host_cut_off(lan, tmp_path):
    """Run 1: the team completes across three hosts. Run 2: host h1's link goes down after
    the first stage; the router drops agent 1 within the lease and agents 2 and 3 finish."""
    ep = f"tcp/{ROUTER}"
    flags = lambda role: ["--mode", "client", "--connect", ep, "--lease-ms", str(LEASE_MS)]  # noqa: E731
    router_args = [ep, "--lease-ms", str(LEASE_MS)]
    s1 = _run(lan, tmp_path / "run1", router_args=router_args, flags=flags, cut=None)
    assert_complete(s1, goal=12)
    assert all(r["alive"] for r in s1["robots"].values()), s1["robots"]

    lan.link("h1", "up")
    s2 = _run(lan, tmp_path / "run2", router_args=router_args, flags=flags, cut="h1")
    assert_complete(s2, goal=12)
    assert s2["reasons"].get("leave", 0) >= 1, s2["reasons"]
    assert not s2["robots"]["1"]["alive"], s2["robots"]


@pytest.mark.timeout(200)
def test_tls_and_authenticated_router_across_namespaces_with_a_cut(lan, tmp_path):
    """The same, through TLS (test CA, the router's certificate names 10.77.0.1) with the
    usrpwd + ACL config: every role its own credentials; h1 is cut after stage 1."""
    certs = tmp_path / "certs"
    subprocess.run([str(DEPLOY / "make-certs.sh"), str(certs), HOSTS["sim"]],
                   check=True, capture_output=True, text=True, timeout=60)
    conf = tmp_path / "secure"
    ep = f"tls/{ROUTER}"
    subprocess.run([sys.executable, str(DEPLOY / "make-secure.py"), "--out", str(conf),
                    "--team", "lan", "--robots", "3", "--router", ep, "--tls", str(certs),
                    "--lease-ms", str(LEASE_MS)],
                   check=True, capture_output=True, text=True, timeout=60)
    flags = lambda role: ["--zenoh-config", str(conf / f"{role}.json5")]  # noqa: E731
    s = _run(lan, tmp_path / "run", router_args=[ep, "--config", str(conf / "router.json5")],
             flags=flags, cut="h1")
    assert_complete(s, goal=12)
    assert not s["robots"]["1"]["alive"], s["robots"]
