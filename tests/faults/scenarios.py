"""The fault scenarios as plain functions: the tests assert on their results and
`measure.py` repeats them and tabulates the figures. Each returns a dict of facts."""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from pathlib import Path

from shared.wire.stagelog import replay
from shared.wire import keys
from shared.wire.messages import Cmd, DecodeError, Scan, Status, decode
from tests.faults.harness import Team, monotonic_visited

# when to kill: (kind, robot or reason, text the line starts with / contains)
MOMENTS = {
    "find-door": ("act", 2, "action=FD("),           # robot 2 driving to its first door
    "inside-door": ("event", 2, "done vertex=d"),    # robot 2 has just reached a door
    "after-first-finisher": ("stage", "done", ""),   # a first-finisher stage was just sent
    "during-broadcast": ("event", 1, "done"),        # an event is out, its stage in flight
}


def _trigger(team: Team, moment, timeout: float = 100.0) -> None:
    """Wait for the moment (wall seconds: robot 2's first FindDoor in office-large comes
    at stage 45, 190 s simulated, which a loaded 2-core box took over 60 s to reach)."""
    kind, who, text = moment
    if kind == "stage":
        team.wait_stage(lambda s: s.reason == who, timeout=timeout)
    elif kind == "act":
        team.wait_line("agent", who, lambda t: t.startswith("ACT") and text in t, timeout)
    else:
        team.wait_line("agent", who, lambda t: t.startswith("EVENT") and text in t, timeout)


def _finish(team: Team, out: dict, timeout: float = 120.0) -> dict:
    end = team.wait_end(timeout)
    stages = team.stages()
    out.update(status=end.status, visited=end.visited, goal=end.goal,
               lost=end.goal - end.visited if end.status == "complete" else None,
               monotonic=monotonic_visited(stages), stages=len(stages),
               unreachable=end.unreachable, stage_lines=stages, end=end)
    return out


def _body_stops(team: Team, robot: int, timeout: float = 15.0) -> dict:
    return team.wait_for(lambda: (lambda r: r if abs(r["vel"]) < 0.02 and abs(r["omega"]) < 0.05
                                  else None)(team.world_robot(robot)), timeout,
                         f"robot {robot}'s body stopping")


def agent_killed(tmp: Path, world: str = "paper-office", moment=MOMENTS["find-door"],
                 victim: int | None = None) -> dict:
    """SIGKILL one agent at a moment; the team restages without it and completes."""
    with Team(tmp, world=world, agent_args=()) as team:
        team.start()
        _trigger(team, moment)
        victim = victim or (moment[1] if isinstance(moment[1], int) else team.robot_ids[-1])
        t_kill = team.kill("agent", victim)
        leave = team.wait_stage(lambda s: s.reason == "leave" and victim not in s.members,
                                after=t_kill, timeout=30)
        out = {"victim": victim, "detect_s": leave.t - t_kill, "leave_sid": leave.sid}
        _finish(team, out)
        body = _body_stops(team, victim)
        out.update(body=body, body_in_world=body["id"] == victim,
                   survivors=sorted(set(team.robot_ids) - {victim}),
                   after_leave=[s for s in out["stage_lines"] if s.sid > leave.sid])
        return out


def agent_hung(tmp: Path, hang_s: float = 2.5, lease_ms: int = 1000) -> dict:
    """SIGSTOP agent 2 with a lowered lease on every process, SIGCONT after `hang_s`."""
    with Team(tmp, lease_ms=lease_ms, agent_args=()) as team:
        team.start()
        seen: list = []  # (time, kind, message) of agent 2's statuses and cmds
        lock = threading.Lock()

        def sink(kind, cls):
            def f(sample):
                try:
                    m = decode(sample.payload.to_bytes(), cls)
                except DecodeError:
                    return
                with lock:
                    seen.append((time.monotonic(), kind, m))
            return f

        team.subscribe(keys.status(team.team, 2), sink("status", Status))
        team.subscribe(keys.cmd(team.team, 2), sink("cmd", Cmd))
        team.subscribe(keys.scan(team.team, 2), sink("scan", Scan))
        team.wait_line("agent", 2, lambda t: t.startswith("ACT") and "FD(" in t)
        held = team.agent_state(2)
        t_stop = team.signal("agent", 2, signal.SIGSTOP)
        leave = team.wait_stage(lambda s: s.reason == "leave" and 2 not in s.members,
                                after=t_stop, timeout=30)
        # the hung robot must not be waited for by worldsim either: stages go on
        team.wait_for(lambda: time.monotonic() - t_stop >= hang_s, hang_s + 1, "the hang")
        t_cont = team.signal("agent", 2, signal.SIGCONT)
        join = team.wait_stage(lambda s: s.reason == "join" and 2 in s.members, after=t_cont,
                               timeout=30)
        stale = team.wait_line("agent", 2, lambda t: t.startswith("STALE"), 10, after=t_cont)
        out = {"detect_s": leave.t - t_stop, "rejoin_s": join.t - t_cont, "leave_sid": leave.sid,
               "join_sid": join.sid, "held_sid": (held["epoch"], held["stage"]),
               "stale_line": stale.text}
        _finish(team, out)
        with lock:
            after = [x for x in seen if x[0] > t_cont]
            out["trace"] = [(round(t - t_stop, 3), k, getattr(m, "tick", None),
                             getattr(m, "epoch", None), getattr(m, "stage", None),
                             getattr(m, "vel", None)) for t, k, m in seen
                            if t > t_stop - 0.3 and (k != "scan" or t > t_cont - 0.1)][:80]
        out["leave_tick"] = leave.tick
        out["trace"] += [(round(ln.t - t_stop, 3), ln.text)
                         for ln in team.agent_lines(2, after=t_stop - 0.5)][:400]
        statuses = [m for _, k, m in after if k == "status"]
        out["first_status_sid"] = (statuses[0].epoch, statuses[0].stage) if statuses else None
        out["status_sids_after"] = [(m.epoch, m.stage) for m in statuses]
        # commands that move the robot after the hang carry a stage newer than the leave
        # (a cmd answering a scan from before the freeze, for a tick the world has long
        # passed, is dropped by worldsim as stale and moves nothing: not counted)
        out["moving_cmds_on_stale"] = [(m.epoch, m.stage, m.tick) for _, k, m in after
                                       if k == "cmd" and (m.vel or m.omega)
                                       and m.tick > leave.tick
                                       and (m.epoch, m.stage) <= leave.sid]
        out["stale_events"] = [ln.text for ln in team.agent_lines(2, "EVENT", after=t_cont)
                               if _sid_of(ln.text) < join.sid]
        return out


def _sid_of(line: str) -> tuple[int, int]:
    for tok in line.split():
        if tok.startswith("stage="):
            e, s = tok[6:].split(".")
            return int(e), int(s)
    return (-1, -1)


def agent_restarted(tmp: Path) -> dict:
    """SIGKILL agent 3, start it again with the same id: it rejoins and takes part."""
    with Team(tmp, agent_args=()) as team:
        team.start()
        team.wait_stage(lambda s: s.stage >= 3)
        t_kill = team.kill("agent", 3)
        leave = team.wait_stage(lambda s: s.reason == "leave", after=t_kill)
        # hold the world's clock while the process starts (~1-2 s of imports on a loaded
        # box), or the survivors may finish the office before it is back
        team.clock("pause")
        t_start = time.monotonic()
        team.restart("agent", 3)
        join = team.wait_stage(lambda s: s.reason == "join" and 3 in s.members, after=t_start)
        team.clock("resume")
        act = team.wait_line("agent", 3, lambda t: t.startswith("ACT"), 20, after=t_start)
        out = {"detect_s": leave.t - t_kill, "rejoin_s": join.t - t_start, "join_sid": join.sid,
               "first_act": act.text}
        _finish(team, out)
        out["acted_after_join"] = [ln.text for ln in team.agent_lines(3, "EVENT", after=t_start)]
        out["join_acts"] = [ln.text for ln in team.agent_lines(3, "ACT", after=t_start)
                            if _sid_of(ln.text) == join.sid]
        return out


def coordinator_restarted(tmp: Path, delete_log: bool = False, down_s: float = 1.0) -> dict:
    """SIGKILL the coordinator mid-run, optionally delete its stage log, start it again."""
    with Team(tmp) as team:
        team.start()
        before = team.wait_stage(lambda s: s.stage >= 5)
        t_kill = team.kill("coordinator")
        # agents stop safely and wait: every body comes to rest while nobody stages
        rest = {r: _body_stops(team, r, timeout=30) for r in team.robot_ids}
        held = {r: team.agent_state(r) for r in team.robot_ids}
        if delete_log:
            team.log_path.unlink()
        team.wait_for(lambda: time.monotonic() - t_kill >= down_s, down_s + 1, "downtime")
        t_start = time.monotonic()
        team.restart("coordinator")
        first = team.wait_stage(after=t_start, timeout=30)
        out = {"recover_s": first.t - t_start, "first": first, "before": before,
               "resting": {r: (round(b["vel"], 3), b["vertex"]) for r, b in rest.items()},
               "held": {r: (h["epoch"], h["stage"]) for r, h in held.items()}}
        _finish(team, out)
        recs = [r for r in replay(team.log_path).records if r["type"] == "stage"]
        out["log_epochs"] = sorted({r["epoch"] for r in recs})
        return out


def worldsim_restarted(tmp: Path, down_s: float = 1.0) -> dict:
    """SIGKILL worldsim mid-run, start it again (a new simulation: robots at their starts)."""
    with Team(tmp, agent_args=()) as team:
        team.start()
        before = team.wait_stage(lambda s: s.stage >= 5)
        t_kill = team.kill("worldsim")
        # stale sensing: no scan arrives, so no command leaves an agent and no stage forms
        team.wait_for(lambda: time.monotonic() - t_kill >= down_s, down_s + 1, "downtime")
        quiet = [s for s in team.stages() if s.t > t_kill + 0.3]
        t_start = time.monotonic()
        team.restart("worldsim")
        first = team.wait_stage(lambda s: s.reason == "restart", after=t_start, timeout=30)

        def stale_lines():
            return [ln.text for ln in list(team.lines)
                    if ln.t > t_start and ln.text.startswith("STALE")]

        # each agent marks its stage stale on its first scan of the new world, which may
        # come after the coordinator's restart stage: wait for them, with a deadline
        with contextlib.suppress(TimeoutError):
            team.wait_for(lambda: len(stale_lines()) >= len(team.robot_ids) or None, 10,
                          "every agent's STALE line")
        stale = stale_lines()
        out = {"recover_s": first.t - t_start, "before": before, "first": first,
               "stages_while_down": len(quiet), "stale_lines": stale}
        _finish(team, out)
        return out


def door_closed_in_front(tmp: Path) -> dict:
    """Close D3,4 as robot 1 sets out for it: its FindDoor fails, the belief drops."""
    with Team(tmp, agent_args=()) as team:
        team.start()
        team.wait_line("agent", 1, lambda t: t.startswith("ACT") and "FD(D3,4)" in t)
        team.door("d3-4", False)
        failed = team.wait_line("agent", 1, lambda t: t.startswith("EVENT") and "failed" in t, 60)
        st = team.wait_stage(lambda s: s.reason == "failed", after=failed.t)
        out = {"failed_line": failed.text, "replan_sid": st.sid}
        _finish(team, out)
        out["beliefs"] = _beliefs(team.log_path, "d3-4")
        out["replan_belief"] = _belief_at(team.log_path, "d3-4", st.sid)
        return out


def doors_make_unreachable(tmp: Path) -> dict:
    """In `tiny`, close both doors of r1 before the agents start: r1 becomes unreachable."""
    with Team(tmp, world="tiny", agent_args=()) as team:
        team.start(agents=False)
        for d in ("d1-3", "d1-2"):
            team.door(d, False)
        team.wait_for(lambda: not any(team.world_state()["doors"][d] for d in ("d1-3", "d1-2")),
                      10, "doors closed")
        for r in team.robot_ids:
            team.start_role("agent", r)
        out = {}
        _finish(team, out)
        out["beliefs"] = {d: _beliefs(team.log_path, d) for d in ("d1-3", "d1-2")}
        out["fails"] = [ln.text for ln in team.lines if "EVENT" in ln.text and "failed" in ln.text]
        return out


def _belief_at(log: Path, door: str, sid: tuple[int, int]) -> int | None:
    """The door's belief (ppm) in the logged stage `sid` (None if no such stage)."""
    for r in replay(log).records:
        if r["type"] == "stage" and (r["epoch"], r["stage"]) == tuple(sid):
            return dict((x[0], x[1]) for x in r["beliefs"])[door]
    return None


def _beliefs(log: Path, door: str) -> list[int]:
    """The door's belief (ppm) along the logged stages, consecutive repeats merged."""
    out: list[int] = []
    for r in replay(log).records:
        if r["type"] == "stage":
            b = dict((x[0], x[1]) for x in r["beliefs"])[door]
            if not out or out[-1] != b:
                out.append(b)
    return out
