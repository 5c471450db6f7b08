"""Look at a running team through Zenoh (`nashteam inspect`).

The key expression (default `nashteam/<team>/**`) selects what is shown:

- the state queryables it intersects (coordinator `state`, `world/state`,
  `agent/<id>/state`) are queried with the expression itself, so only what it selects
  answers;
- liveliness tokens under it (`alive/**`) are listed with a liveliness query;
- publish-only keys under it (stage, end, status, event, pose, scan, cmd, door, control)
  are listened to for `--wait` seconds and the latest sample of each key is shown. For
  keys that publish only on change (stage, status, door) and stayed silent, the latest
  value is taken from the queryable that holds it (coordinator state, agent state,
  world state) and marked with that source.

`--watch` instead subscribes and prints one line per stage, status change, event, vertex
change, door change, membership change and end, until Ctrl-C or `--duration`.
"""

from __future__ import annotations

import json
import sys
import time

import msgpack

from shared.wire import keys
from shared.wire.messages import (Cmd, Control, DecodeError, DoorState, End, Event, Pose, Scan,
                             Stage, Status, as_dict, decode)
from shared.wire.transport import Inbox

__all__ = ["snapshot", "render", "watch", "settle", "show"]


def _published(team: str) -> list[tuple[str, str, type]]:
    return [(keys.stage(team), "stage", Stage), (keys.end(team), "end", End),
            (keys.all_status(team), "status", Status), (keys.all_events(team), "event", Event),
            (keys.all_poses(team), "pose", Pose), (keys.all_scans(team), "scan", Scan),
            (keys.all_cmds(team), "cmd", Cmd), (keys.all_doors(team), "door", DoorState),
            (keys.all_control(team), "control", Control)]


def _plain(x):
    """msgpack data made JSON-friendly (bytes as hex, tuples as lists, keys as str)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (bytes, bytearray)):
        return bytes(x).hex()
    return x


def _decode_sample(key: str, payload: bytes, pats) -> tuple[str, dict]:
    import zenoh

    ke = zenoh.KeyExpr(key)
    for pat, kind, typ in pats:
        if pat.intersects(ke):
            try:
                m = decode(payload, typ)
            except DecodeError as e:
                return kind, {"undecodable": str(e)}
            d = as_dict(m)
            if kind == "stage":
                from shared.core.stage import StageInput
                try:
                    si = StageInput.decode(m.input)
                    d["input"] = {"digest": si.digest(), "members": [
                        [x.robot, x.vertex] for x in si.members], "visited": list(si.visited)}
                except ValueError:
                    d["input"] = {"undecodable": True}
            return kind, _plain(d)
    return "other", {"bytes": len(payload)}


def settle(session, limit: float) -> None:
    """Let a peer session learn the rest of the mesh (gossip links to processes it did
    not connect to directly form just after open): wait until its peer count has been
    steady for 0.3 s, at most `limit` seconds."""
    t_end = time.monotonic() + limit
    seen, since = -1, time.monotonic()
    while time.monotonic() < t_end:
        n = len(list(session.info.peers_zid()))
        if n != seen:
            seen, since = n, time.monotonic()
        elif time.monotonic() - since >= 0.3:
            return
        time.sleep(0.05)


def snapshot(session, team: str, ke, wait: float, timeout: float) -> dict:
    """What the key expression selects now, as plain data (the --json output)."""
    import zenoh

    pats = [(zenoh.KeyExpr(k), kind, typ) for k, kind, typ in _published(team)]
    q_state, q_world, q_agents = (zenoh.KeyExpr(keys.state(team)),
                                  zenoh.KeyExpr(keys.world_state(team)),
                                  zenoh.KeyExpr(keys.all_agent_states(team)))
    alive_ke = zenoh.KeyExpr(keys.all_alive(team))
    out: dict = {"keyexpr": str(ke), "team": team}
    inbox = Inbox()
    sub = None
    if any(p.intersects(ke) for p, _, _ in pats):
        sub = session.declare_subscriber(ke, inbox.sink("sample"))
    t0 = time.monotonic()
    deadline = t0 + timeout
    if alive_ke.intersects(ke):
        out["alive"] = _alive(session, ke, timeout)
    team_alive = _alive(session, alive_ke, timeout)  # who should answer below
    # queryables: asked with the expression itself, so only what it selects answers
    queried = [n for n, q in (("coordinator", q_state), ("world", q_world), ("agents", q_agents))
               if q.intersects(ke)]
    while queried:
        got = _query(session, ke, q_state, q_world, q_agents, max(0.1, deadline - time.monotonic()))
        for name in ("coordinator", "world"):
            if name in got:
                out[name] = got[name]
        out.setdefault("agents", {}).update(got.get("agents", {}))
        # a peer link still forming answers nothing yet: ask again while a live process
        # that should answer has not (bounded by the timeout)
        missing = _missing(out, team_alive, queried, ke, q_state, q_world, team)
        if not missing or time.monotonic() + 0.2 > deadline:
            break
        time.sleep(0.2)
    if queried:
        for name, q in (("coordinator", q_state), ("world", q_world)):
            if name in queried and name not in out and ke.includes(q):
                out[name] = None  # asked for, no answer
        if "agents" not in queried:
            out.pop("agents", None)
    if sub is not None:
        left = wait - (time.monotonic() - t0)
        if left > 0:
            time.sleep(left)
        sub.undeclare()
        latest: dict[str, dict] = {}
        for _, s in inbox.drain():
            key = str(s.key_expr)
            kind, val = _decode_sample(key, s.payload.to_bytes(), pats)
            latest[key] = {"kind": kind, "source": "sample", "value": val}
        _fallbacks(session, team, ke, latest, out, timeout)
        out["latest"] = dict(sorted(latest.items()))
    if out.get("agents"):
        out["digests"] = _digests(out["agents"])
    return out


def _alive(session, ke, timeout: float) -> list[str]:
    return sorted({str(ok.key_expr) for ok in _answers(session.liveliness(), ke, 256, timeout)})


def _answers(source, ke, capacity: int, timeout: float):
    """The successful replies to a get on `source` (a session or its liveliness)."""
    from zenoh.handlers import FifoChannel

    for r in source.get(ke, FifoChannel(capacity), timeout=timeout):
        ok = getattr(r, "ok", None)
        if ok is not None:
            yield ok


def _unpack(ok):
    """A reply's msgpack payload as JSON-friendly data."""
    return _plain(msgpack.unpackb(ok.payload.to_bytes(), raw=False, strict_map_key=False))


def _query(session, ke, q_state, q_world, q_agents, timeout: float) -> dict:
    """One round of the state queryables the expression selects."""
    import zenoh

    got: dict = {}
    for ok in _answers(session, ke, 256, timeout):
        rk = zenoh.KeyExpr(str(ok.key_expr))
        try:
            data = _unpack(ok)
        except Exception:  # a queryable answering garbage is shown, not fatal
            data = {"undecodable": True}
        if q_state.intersects(rk):
            got["coordinator"] = data
        elif q_world.intersects(rk):
            got["world"] = data
        elif q_agents.intersects(rk):
            got.setdefault("agents", {})[str(keys.parse_robot(str(rk)))] = data
    return got


def _missing(out: dict, alive: list[str], queried: list[str], ke, q_state, q_world,
             team: str) -> list[str]:
    """Live processes (by their tokens) whose state the expression selects but that
    have not answered yet."""
    missing = []
    roles = {who[0] for who in map(keys.parse_alive, alive) if who is not None}
    if "coordinator" in queried and "coordinator" not in out and \
            "coordinator" in roles and ke.includes(q_state):
        missing.append("coordinator")
    if "world" in queried and "world" not in out and \
            "worldsim" in roles and ke.includes(q_world):
        missing.append("world")
    if "agents" in queried:
        for tok in alive:
            role = keys.parse_alive(tok)
            if role and role[0] == "agent" and role[1] not in out.get("agents", {}):
                import zenoh
                if ke.intersects(zenoh.KeyExpr(keys.agent_state(team, role[1]))):
                    missing.append(f"agent {role[1]}")
    return missing


def _fallbacks(session, team: str, ke, latest: dict, out: dict, timeout: float) -> None:
    """Latest values of silent on-change keys from the queryables that hold them."""
    import zenoh

    def ask(key: str):
        if key == keys.state(team) and "coordinator" in out:
            return out["coordinator"]
        if key == keys.world_state(team) and "world" in out:
            return out["world"]
        return next((_unpack(ok) for ok in _answers(session, key, 64, timeout)), None)

    if zenoh.KeyExpr(keys.all_status(team)).intersects(ke):
        agents = out.get("agents")
        if agents is None:
            agents = {str(keys.parse_robot(str(ok.key_expr))): _unpack(ok)
                      for ok in _answers(session, keys.all_agent_states(team), 256, timeout)}
        for rid, a in sorted(agents.items()):
            k = keys.status(team, rid)
            if k not in latest and zenoh.KeyExpr(k).intersects(ke):
                latest[k] = {"kind": "status", "source": keys.agent_state(team, rid), "value": a}
    if zenoh.KeyExpr(keys.stage(team)).intersects(ke) and keys.stage(team) not in latest:
        c = ask(keys.state(team))
        if c and c.get("stage") is not None:
            latest[keys.stage(team)] = {"kind": "stage", "source": keys.state(team), "value": {
                k: c.get(k) for k in ("epoch", "stage", "reason", "tick", "stage_digest",
                                      "members", "visited")}}
    if zenoh.KeyExpr(keys.all_doors(team)).intersects(ke):
        w = ask(keys.world_state(team))
        for door, is_open in sorted(((w or {}).get("doors") or {}).items()):
            k = keys.door(team, door)
            if k not in latest and zenoh.KeyExpr(k).intersects(ke):
                latest[k] = {"kind": "door", "source": keys.world_state(team),
                             "value": {"door": door, "open": is_open}}


def _digests(agents: dict) -> dict:
    by_stage: dict[str, dict] = {}
    for rid, a in agents.items():
        if not isinstance(a, dict) or not a.get("input_digest"):
            continue
        sid = f"{a.get('epoch')}:{a.get('stage')}"
        by_stage.setdefault(sid, {})[rid] = (a["input_digest"], a.get("solution_digest", ""))
    agree = all(len({i for i, _ in v.values()}) == 1 and len({s for _, s in v.values()}) == 1
                for v in by_stage.values())
    return {"agree": agree and len(by_stage) <= 1, "stages": sorted(by_stage),
            "per_robot": {r: {"stage": sid, "input": i, "solution": s}
                          for sid, v in by_stage.items() for r, (i, s) in v.items()}}


def _short(d: str | None) -> str:
    return (d or "-")[:8]


def render(snap: dict) -> str:
    """The readable table of a snapshot."""
    co, world, agents = snap.get("coordinator"), snap.get("world"), snap.get("agents")
    L = [f"key expression {snap['keyexpr']}"]
    if "coordinator" in snap:
        L += _coordinator_lines(co)
    if "world" in snap:
        L.append("worldsim: no answer (not running?)" if world is None else
                 f"world t={world.get('t', 0):.2f} s tick {world.get('tick')} "
                 f"mode {world.get('mode')} paused {world.get('paused')}")
    L += _robot_table(co, world, agents)
    L += _digest_lines(snap.get("digests"), co)
    L += _door_lines(co, world)
    if co or agents or world:
        L.append(_drops_line(co, agents, world))
    if "alive" in snap:
        L.append("alive: " + (" ".join(k.split("/alive/", 1)[-1] for k in snap["alive"]) or "none"))
    if "latest" in snap:
        L.append(f"latest publications ({len(snap['latest'])} keys):")
        for k, v in snap["latest"].items():
            src = "" if v["source"] == "sample" else f"   [from {v['source']}]"
            L.append(f"  {k}  {_brief(v['kind'], v['value'])}{src}")
    return "\n".join(L)


def _coordinator_lines(co: dict | None) -> list[str]:
    """The coordinator's team, stage, members and visited set, or that it did not answer."""
    if co is None:
        return ["coordinator: no answer (not running?)"]
    sid = f"{co.get('epoch')}:{co.get('stage')}" if co.get("stage") is not None else "none"
    vis, goal = co.get("visited") or [], co.get("goal") or []
    return [f"team {co.get('team')}  world {co.get('world')}  status {co.get('status')}  "
            f"stage {sid} ({co.get('reason') or '-'}, tick {co.get('tick')})  "
            f"input {_short(co.get('stage_digest'))}",
            f"members {' '.join(map(str, co.get('members') or [])) or '-'}  "
            f"expected {' '.join(map(str, co.get('expected') or []))}  "
            f"worldsim {'alive' if co.get('worldsim_alive') else 'gone'}",
            f"visited {len(vis)}/{len(goal)}: {' '.join(vis)}"]


def _robot_table(co: dict | None, world: dict | None, agents: dict | None) -> list[str]:
    """One table row per robot any of the three states names (none when there is none)."""
    robots = sorted({*((co or {}).get("robots") or {}), *(agents or {}),
                     *(str(r.get("id")) for r in (world or {}).get("robots") or [])},
                    key=lambda x: (len(x), x))
    if not (robots and (co or agents or world)):
        return []
    head = ["robot", "alive", "vertex", "action", "stage", "input", "solution", "mode",
            "dist m", "energy", "x", "y"]
    wpos = {str(r.get("id")): r for r in (world or {}).get("robots") or []}
    rows = [_robot_row(r, ((co or {}).get("robots") or {}).get(r) or {},
                       (agents or {}).get(r) or {}, wpos.get(r) or {}) for r in robots]
    return [_table(head, rows)]


def _robot_row(r: str, c: dict, a: dict, w: dict) -> list[str]:
    """Robot r's row from the coordinator's (c), its agent's (a) and worldsim's (w) state."""
    alive = c.get("alive")
    x = w.get("x", c.get("x"))
    y = w.get("y", c.get("y"))
    return [r, "-" if alive is None else ("yes" if alive else "no"),
            str(a.get("vertex") or w.get("vertex") or c.get("vertex") or "-"),
            str(a.get("action") or c.get("action") or "-"),
            f"{a['epoch']}:{a['stage']}" if a.get("stage") is not None else "-",
            _short(a.get("input_digest")), _short(a.get("solution_digest")),
            str(a.get("mode", "-")),
            f"{a.get('distance', c.get('distance', 0.0)) or 0.0:.2f}",
            f"{a.get('energy', c.get('energy', 0.0)) or 0.0:.2f}",
            "-" if x is None else f"{x:.2f}", "-" if y is None else f"{y:.2f}"]


def _digest_lines(dg: dict | None, co: dict | None) -> list[str]:
    """Whether the agents' digests agree, and how many disagreements the coordinator saw."""
    L = []
    per = dg["per_robot"] if dg else {}
    if dg and dg["agree"] and per:
        one = next(iter(per.values()))
        L.append(f"digests agree at stage {one['stage']}: input {_short(one['input'])} "
                 f"solution {_short(one['solution'])}")
    elif per:
        L.append("digests DISAGREE: " + "; ".join(
            f"robot {r} stage {v['stage']} input {_short(v['input'])} "
            f"solution {_short(v['solution'])}" for r, v in sorted(per.items())))
    if co and co.get("disagreements"):
        L.append(f"coordinator saw {len(co['disagreements'])} digest disagreements")
    return L


def _door_lines(co: dict | None, world: dict | None) -> list[str]:
    """Each door's true state (worldsim) and the team's open belief (coordinator)."""
    if not (world or co):
        return []
    doors = (world or {}).get("doors") or {}
    beliefs = (co or {}).get("beliefs") or {}
    if not (doors or beliefs):
        return []
    return ["doors: " + "  ".join(f"{d} {'open' if doors.get(d, True) else 'CLOSED'}"
                                  + (f" o={beliefs[d]:.2f}" if d in beliefs else "")
                                  for d in (list(doors) or list(beliefs)))]


def _drops_line(co: dict | None, agents: dict | None, world: dict | None) -> str:
    """The messages each process dropped, by reason."""
    drops = []
    if co and co.get("drops"):
        drops.append(f"coordinator {_counts(co['drops'])}")
    for r, a in sorted((agents or {}).items()):
        if isinstance(a, dict) and a.get("drops"):
            drops.append(f"agent {r} {_counts(a['drops'])}")
    if world and world.get("drops"):
        drops.append(f"worldsim {_counts(world['drops'])}")
    return "drops: " + ("; ".join(drops) if drops else "none")


def _counts(d: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(d.items()))


def _brief(kind: str, v: dict) -> str:
    if not isinstance(v, dict):
        return str(v)
    if kind == "status":
        return (f"stage {v.get('epoch')}:{v.get('stage')} vertex {v.get('vertex')} "
                f"action {v.get('action')} input {_short(v.get('input_digest'))} "
                f"solution {_short(v.get('solution_digest'))}")
    if kind == "stage":
        inp = v.get("input") if isinstance(v.get("input"), dict) else {}
        return (f"stage {v.get('epoch')}:{v.get('stage')} {v.get('reason')} tick {v.get('tick')} "
                f"input {_short(inp.get('digest') or v.get('stage_digest'))}")
    if kind == "pose":
        return f"t={v.get('t', 0):.2f} x={v.get('x', 0):.2f} y={v.get('y', 0):.2f} {v.get('vertex')}"
    if kind == "scan":
        return "ranges " + " ".join(f"{r:.2f}" for r in v.get("ranges", []))
    if kind == "cmd":
        return f"tick {v.get('tick')} v={v.get('vel', 0):.2f} w={v.get('omega', 0):.2f}"
    if kind == "door":
        return f"{v.get('door')} {'open' if v.get('open') else 'closed'}"
    if kind == "event":
        return f"{v.get('event')} stage {v.get('epoch')}:{v.get('stage')} vertex {v.get('vertex')}"
    if kind == "end":
        return f"{v.get('status')} visited {len(v.get('visited') or [])}"
    return json.dumps(v)[:100]


def _table(head: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(x) for x in col) for col in zip(head, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*r) for r in rows])


def watch(session, team: str, ke, as_json: bool, duration: float, stop) -> int:
    """Print one line per change under the key expression until stopped."""
    import zenoh

    pats = [(zenoh.KeyExpr(k), kind, typ) for k, kind, typ in _published(team)]
    inbox = Inbox()
    subs = [session.declare_subscriber(ke, inbox.sink("sample"))]
    if zenoh.KeyExpr(keys.all_alive(team)).intersects(ke):
        subs.append(session.liveliness().declare_subscriber(ke, inbox.sink("alive"),
                                                            history=True))
    changes = _Changes(as_json)
    t0 = time.monotonic()
    try:
        while not stop.is_set() and not (duration and time.monotonic() - t0 >= duration):
            inbox.wait(0.1)
            for tag, s in inbox.drain():
                key = str(s.key_expr)
                if tag == "alive":
                    put = s.kind == zenoh.SampleKind.PUT
                    changes.emit("join" if put else "leave", key.split("/alive/", 1)[-1],
                                 {"key": key})
                    continue
                kind, v = _decode_sample(key, s.payload.to_bytes(), pats)
                if "undecodable" not in v:
                    changes.sample(key, kind, v)
    finally:
        for s in subs:
            s.undeclare()
    return 0


class _Changes:
    """The watch's output: a line per stage, event, end and control, and per change of a
    robot's status or vertex or of a door's state."""

    def __init__(self, as_json: bool):
        self.as_json = as_json
        self._status: dict[str, tuple] = {}
        self._vertex: dict[str, str] = {}
        self._door: dict[str, bool] = {}

    def emit(self, what: str, text: str, data: dict) -> None:
        """Print one change: its text after the time, or its data as one JSON object."""
        if self.as_json:
            print(json.dumps({"what": what, **data}, sort_keys=True), flush=True)
        else:
            print(f"{time.strftime('%H:%M:%S')} {what.upper():7} {text}", flush=True)

    def sample(self, key: str, kind: str, v: dict) -> None:
        """The line a decoded sample of `kind` on `key` makes, if it tells something new."""
        if kind == "stage":
            self._stage(key, v)
        elif kind == "status":
            self._status_change(key, v)
        elif kind == "event":
            self.emit("event", f"robot {v['robot']} {_brief('event', v)} {v.get('reason', '')}",
                      {"key": key, **v})
        elif kind == "pose":
            self._vertex_change(key, v)
        elif kind == "door":
            if self._door.get(key) != v["open"]:
                self._door[key] = v["open"]
                self.emit("door", _brief("door", v), {"key": key, "door": v["door"],
                                                      "open": v["open"]})
        elif kind == "end":
            self.emit("end", f"{v['status']} visited {len(v['visited'])} "
                      f"unreachable {' '.join(v['unreachable']) or '-'}", {"key": key, **v})
        elif kind == "control":
            self.emit("control", f"{v['verb']} {v.get('door', '')}", {"key": key, **v})

    def _stage(self, key: str, v: dict) -> None:
        inp = v.get("input") or {}
        self.emit("stage", f"{v['epoch']}:{v['stage']} {v['reason']} tick {v['tick']} "
                  f"members {' '.join(str(m[0]) for m in inp.get('members', []))} "
                  f"visited {len(inp.get('visited', []))} input {_short(inp.get('digest'))}",
                  {"key": key, **{k: v[k] for k in ("epoch", "stage", "reason", "tick")},
                   "visited": inp.get("visited"), "digest": inp.get("digest")})

    def _status_change(self, key: str, v: dict) -> None:
        sig = (v["epoch"], v["stage"], v["vertex"], v["action"], v["input_digest"],
               v["solution_digest"], v["mode"])
        if self._status.get(key) == sig:
            return
        self._status[key] = sig
        self.emit("status", f"robot {v['robot']} {_brief('status', v)} {v['mode']}",
                  {"key": key, **{k: v[k] for k in (
                      "robot", "epoch", "stage", "vertex", "action", "input_digest",
                      "solution_digest", "mode")}})

    def _vertex_change(self, key: str, v: dict) -> None:
        old = self._vertex.get(key)
        if old == v["vertex"]:
            return
        self._vertex[key] = v["vertex"]
        self.emit("vertex", f"robot {v['robot']} {old or '-'} -> {v['vertex']} t={v['t']:.2f}",
                  {"key": key, "robot": v["robot"], "vertex": v["vertex"], "t": v["t"]})


def show(session, team: str, ke, *, as_json: bool, watching: bool, wait: float,
         timeout: float, duration: float, stop) -> int:
    """Print one snapshot of what `ke` selects (or, watching, one line per change)."""
    settle(session, min(2.0, timeout))
    if watching:
        return watch(session, team, ke, as_json, duration, stop)
    snap = snapshot(session, team, ke, wait, timeout)
    if as_json:
        json.dump(snap, sys.stdout, indent=1, sort_keys=True)
        print()
    else:
        print(render(snap))
    return 0
