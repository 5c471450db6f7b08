"""Malformed command lines: exit status 2, one clear message, no traceback."""

from __future__ import annotations

import subprocess
from concurrent.futures import ThreadPoolExecutor

import pytest

from shared.wire.supervise import free_ports, python_cmd

pytestmark = pytest.mark.timeout(120)

(_PORT,) = free_ports(1)
_EP = f"tcp/127.0.0.1:{_PORT}"

BAD = {
    "unknown flag": ["agent", "--id", "1", "--warp-drive"],
    "agent id not in the world": ["agent", "--id", "9", "--world", "paper-office"],
    "agent id not a number": ["agent", "--id", "one"],
    "agent without id": ["agent", "--world", "paper-office"],
    "negative max speed": ["agent", "--id", "1", "--max-speed", "-1"],
    "coordinator --robots 0": ["coordinator", "--robots", "0"],
    "coordinator --robots beyond the world": ["coordinator", "--robots", "7"],
    "run --robots 0": ["run", "paper-office", "--robots", "0"],
    "bad team name": ["coordinator", "--team", "Team One!"],
    "bad endpoint": ["coordinator", "--listen", "nonsense", "--log", "/tmp/x.log"],
    "endpoint port not a number": ["agent", "--id", "1", "--connect", "tcp/999.1.1.1:abc"],
    "endpoint port out of range": ["worldsim", "--listen", "tcp/127.0.0.1:70000"],
    "endpoint host not an address": ["coordinator", "--connect", "tcp/999.1.1.1:7447"],
    "negative lease": ["agent", "--id", "1", "--lease-ms", "-5"],
    "missing world file": ["worldsim", "--world", "/nonexistent/world.json"],
    "missing world for run": ["run", "no-such-world"],
    "door state maybe": ["worldsim", "--door", "d2-3=maybe"],
    "unknown door": ["worldsim", "--door", "d99-98=open"],
    "negative rate": ["worldsim", "--rtf", "-2"],
    "negative idle rate": ["worldsim", "--idle-rtf", "-1"],
    "tick rate not dividing physics": ["worldsim", "--tick-hz", "7"],
    "negative settle": ["coordinator", "--settle", "-1"],
    "unknown subcommand": ["teleport"],
    "bad game": ["coordinator", "--game", "chess"],
    "lease not a number": ["agent", "--id", "1", "--lease-ms", "soon"],
    "run --rtf -1": ["run", "paper-office", "--rtf", "-1"],
    "run --rtf nan": ["run", "paper-office", "--rtf", "nan"],
    "run --rtf inf": ["run", "paper-office", "--rtf", "inf"],
    "run --timeout 0": ["run", "paper-office", "--timeout", "0"],
    "run --timeout -1": ["run", "paper-office", "--timeout", "-1"],
    "run --run-dir cannot be made": ["run", "paper-office", "--run-dir", "/proc/nashteam-run"],
    "worldgen --robots 500": ["worldgen", "--rooms", "3", "--seed", "1", "--robots", "500",
                              "-o", "/dev/null"],
    "worldgen robots beyond the office": ["worldgen", "--rooms", "3", "--seed", "1",
                                          "--robots", "150", "-o", "/dev/null"],
    "worldsim --robots 0": ["worldsim", "--robots", "0"],
    "worldsim --rtf nan": ["worldsim", "--rtf", "nan"],
    "missing zenoh config": ["agent", "--id", "1", "--zenoh-config", "/nonexistent/z.json5"],
    "client cannot reach its router": ["agent", "--id", "1", "--mode", "client",
                                       "--connect", _EP],
    "worldsim client cannot reach its router": ["worldsim", "--mode", "client",
                                                "--connect", _EP],
}


def _run(args):
    return subprocess.run(python_cmd(*args), capture_output=True, text=True, timeout=30)


def test_each_malformed_command_line_exits_2_with_one_clear_message():
    with ThreadPoolExecutor(max_workers=4) as ex:
        results = dict(zip(BAD, ex.map(_run, BAD.values())))
    bad = {}
    for name, r in results.items():
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        msgs = [ln for ln in err if "error" in ln.lower() or "invalid" in ln.lower()]
        if r.returncode != 2 or "Traceback" in r.stderr + r.stdout or len(msgs) != 1:
            bad[name] = (r.returncode, r.stderr[-600:])
        print(f"{name:40s} -> {r.returncode}: {msgs[0] if msgs else err[-1:]}")
    assert not bad, bad
    assert len(BAD) >= 15


def test_run_dir_that_is_a_file_and_malformed_config_exit_2(tmp_path):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "bad.json5").write_text('{ mode: "peer", listen: [')
    cases = {"--run-dir is a file": ["run", "paper-office", "--run-dir", str(tmp_path / "afile")],
             "malformed zenoh config": ["coordinator", "--zenoh-config", str(tmp_path / "bad.json5"),
                                        "--log", str(tmp_path / "x.log")]}
    for name, args in cases.items():
        r = _run(args)
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        print(f"{name:40s} -> {r.returncode}: {err}")
        assert r.returncode == 2 and len(err) == 1 and "Traceback" not in r.stderr, (name, r.stderr)


@pytest.mark.parametrize("role", [["worldsim"], ["agent", "--id", "1"], ["coordinator"]])
def test_a_listen_port_in_use_exits_2_with_one_line(tmp_path, role):
    import socket

    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        ep = f"tcp/127.0.0.1:{held.getsockname()[1]}"
        r = subprocess.run(python_cmd(*role, "--listen", ep, "--log", str(tmp_path / "x.log"))
                           if role[0] == "coordinator" else python_cmd(*role, "--listen", ep),
                           capture_output=True, text=True, timeout=30, cwd=tmp_path)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    print(f"{role[0]} on a taken port -> {r.returncode}: {err}")
    assert r.returncode == 2 and len(err) == 1 and "Traceback" not in r.stderr + r.stdout
    assert "Address already in use" in err[0]


def test_run_with_a_bad_team_name_exits_2():
    r = _run(["run", "paper-office", "--team", "a/b"])
    assert r.returncode == 2 and "Traceback" not in r.stderr
