"""Repeat the key fault scenarios and print the results table of docs/faults.md.

Run by hand: `PYTHONPATH=. .venv/bin/python tests/faults/measure.py [REPEATS]` (default 3).
Detection: fault -> the coordinator's reacting STAGE line (leave); recovery: restart ->
the first STAGE of the recovered team (rejoin for a hang)."""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from tests.faults import scenarios as sc

SCENARIOS = {
    "agent SIGKILL, paper, FindDoor": (lambda t: sc.agent_killed(t, "paper-office",
                                                                 sc.MOMENTS["find-door"]),
                                       "detect_s", None),
    "agent SIGKILL, paper, after first finisher": (
        lambda t: sc.agent_killed(t, "paper-office", sc.MOMENTS["after-first-finisher"]),
        "detect_s", None),
    "agent SIGKILL, office-large, FindDoor": (
        lambda t: sc.agent_killed(t, "office-large", sc.MOMENTS["find-door"]), "detect_s", None),
    "agent SIGSTOP 2.5 s, lease 1000 ms": (lambda t: sc.agent_hung(t), "detect_s", "rejoin_s"),
    "agent restarted, same id": (sc.agent_restarted, "detect_s", "rejoin_s"),
    "coordinator restarted, log kept": (sc.coordinator_restarted, None, "recover_s"),
    "coordinator restarted, log deleted": (lambda t: sc.coordinator_restarted(t, True), None,
                                           "recover_s"),
    "worldsim restarted": (sc.worldsim_restarted, None, "recover_s"),
}


def _fmt(xs: list[float]) -> str:
    return f"{statistics.median(xs) * 1000:.0f} / {max(xs) * 1000:.0f}" if xs else "-"


def main(repeats: int) -> None:
    rows = []
    for name, (fn, det, rec) in SCENARIOS.items():
        d, r, done, lost = [], [], 0, 0
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    out = fn(Path(tmp))
                except Exception as e:  # a failed run is a result, not a crash of the table
                    print(f"{name}: {type(e).__name__}: {e}", file=sys.stderr)
                    continue
            if det:
                d.append(out[det])
            if rec:
                r.append(out[rec])
            done += out["status"] == "complete"
            lost += out["lost"] or 0
        rows.append((name, repeats, _fmt(d), _fmt(r), f"{done}/{repeats}", lost))
        print(rows[-1], file=sys.stderr, flush=True)
    print("| scenario | runs | detection ms (median / max) | recovery ms (median / max) "
          "| completed | sectors lost |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(map(str, row)) + " |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
