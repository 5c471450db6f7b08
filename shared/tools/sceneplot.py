"""A recording's Foxglove channels, decoded and drawn (`scene.png`).

`decode` reads one message of a derived channel against the schema stored in the file
(protobuf FileDescriptorSets through google.protobuf, JSON schemas through json), so
what is drawn is exactly what Foxglove receives. `draw` renders the last state of those
channels: the `/office` scene (sector colours, walls, doors, furniture as the file says
them), every robot's `/robot/<id>/trail`, its last `/robot/<id>/scan` rays and its
`/robots` body and label, titled by the last `/team` message.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from shared.wire.recording import RAW_PREFIX, Message, Schema, iter_messages

__all__ = ["decode", "final_state", "draw"]

_CLASSES: dict[Schema, object] = {}


def _message_class(schema: Schema):
    cls = _CLASSES.get(schema)
    if cls is None:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        pool = descriptor_pool.DescriptorPool()
        for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(fd)
        cls = _CLASSES[schema] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(schema.name))
    return cls


def decode(msg: Message):
    """A derived message decoded against its channel's schema: a protobuf message object
    (encoding `protobuf`) or a dict (`json`); ValueError for anything else."""
    if msg.schema is None:
        raise ValueError(f"{msg.topic}: no schema")
    if msg.encoding == "protobuf" and msg.schema.encoding == "protobuf":
        from google.protobuf.message import DecodeError

        try:
            return _message_class(msg.schema).FromString(msg.data)
        except DecodeError as e:
            raise ValueError(f"{msg.topic}: {e}") from None
    if msg.encoding == "json" and msg.schema.encoding == "jsonschema":
        obj = json.loads(msg.data)
        if not isinstance(obj, dict):
            raise ValueError(f"{msg.topic}: not a JSON object")
        return obj
    raise ValueError(f"{msg.topic}: encoding {msg.encoding!r} with a {msg.schema.encoding!r} schema")


def final_state(path: str | Path) -> dict:
    """The last message of each derived topic, decoded, and the last entity of each id on
    the scene topics (`/office`, `/robots`): {"topics": {...}, "entities": {...}}."""
    _header, msgs = iter_messages(path)
    topics: dict[str, object] = {}
    entities: dict[str, object] = {}
    for m in msgs:
        if m.topic.startswith(RAW_PREFIX) or m.topic in ("/log", "/tf"):
            continue
        obj = decode(m)
        topics[m.topic] = obj
        if m.topic in ("/office", "/robots"):
            for e in obj.entities:
                entities[e.id] = e
    return {"topics": topics, "entities": entities}


def _rgba(c) -> tuple[float, float, float, float]:
    return (c.r, c.g, c.b, c.a)


def _yaw(q) -> float:
    return 2 * math.atan2(q.z, q.w)


def _office(ax, entities: dict) -> None:
    from matplotlib.patches import Circle, Rectangle

    for eid, e in sorted(entities.items()):
        if eid.startswith("sector/") or eid == "furniture":
            for c in e.cubes:
                p, s = c.pose.position, c.size
                ax.add_patch(Rectangle((p.x - s.x / 2, p.y - s.y / 2), s.x, s.y,
                                       facecolor=_rgba(c.color), edgecolor="none",
                                       zorder=1 if eid != "furniture" else 2))
            for t in e.texts:
                ax.text(t.pose.position.x - 0.4, t.pose.position.y, t.text, fontsize=7,
                        va="center", zorder=6)
        elif eid == "walls":
            for ln in e.lines:
                pts = ln.points
                for a, b in zip(pts[0::2], pts[1::2]):
                    ax.plot([a.x, b.x], [a.y, b.y], "-", color=_rgba(ln.color)[:3], lw=2.2,
                            zorder=3, solid_capstyle="butt")
        elif eid.startswith("door/"):
            for c in e.cylinders:
                ax.add_patch(Circle((c.pose.position.x, c.pose.position.y), c.size.x / 2,
                                    facecolor=_rgba(c.color), edgecolor=_rgba(c.color)[:3],
                                    lw=1.0, zorder=3.5))
            for t in e.texts:
                ax.text(t.pose.position.x, t.pose.position.y, t.text, fontsize=5.5,
                        ha="center", va="center", zorder=6)


def _robots(ax, state: dict) -> None:
    from matplotlib.patches import Circle

    topics, entities = state["topics"], state["entities"]
    for eid, e in sorted(entities.items()):
        if not eid.startswith("robot/"):
            continue
        rid = eid.split("/", 1)[1]
        body = e.cylinders[0]
        colour = _rgba(body.color)[:3]
        trail = topics.get(f"/robot/{rid}/trail")
        if trail is not None and trail.poses:
            ax.plot([p.position.x for p in trail.poses], [p.position.y for p in trail.poses],
                    "-", color=colour, lw=1.8, alpha=0.85, zorder=4)
        scan = topics.get(f"/robot/{rid}/scan")
        if scan is not None:
            o, th = scan.pose.position, _yaw(scan.pose.orientation)
            n = len(scan.ranges)
            for i, r in enumerate(scan.ranges):
                a = th + scan.start_angle + i * (scan.end_angle - scan.start_angle) / max(1, n - 1)
                ax.plot([o.x, o.x + r * math.cos(a)], [o.y, o.y + r * math.sin(a)], "-",
                        color=colour, lw=0.7, alpha=0.6, zorder=5)
        p = body.pose.position
        ax.add_patch(Circle((p.x, p.y), body.size.x / 2, facecolor=colour, edgecolor="black",
                            zorder=7))
        th = _yaw(body.pose.orientation)
        ax.plot([p.x, p.x + body.size.x / 2 * math.cos(th)],
                [p.y, p.y + body.size.x / 2 * math.sin(th)], "-", color="white", lw=1.5, zorder=8)
        if e.texts:
            ax.annotate(e.texts[0].text, (p.x, p.y), xytext=(8, 8), textcoords="offset points",
                        fontsize=8, color=colour, zorder=9,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec=colour, alpha=0.85))


def draw(path: str | Path, png: str | Path) -> dict:
    """Draw the recording's last scene (as its derived channels carry it) into `png`;
    return the decoded final state."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    state = final_state(path)
    fig, ax = plt.subplots(figsize=(12, 9), dpi=100)
    _office(ax, state["entities"])
    _robots(ax, state)
    team = state["topics"].get("/team") or {}
    ax.set_title(f"{Path(path).name}: scene from its Foxglove channels; stage "
                 f"{team.get('epoch', '?')}:{team.get('stage', '?')}, visited "
                 f"{team.get('visited_count', '?')}/{team.get('goal_count', '?')}, "
                 f"{team.get('status', '?')}", fontsize=10)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m] (frame office)")
    ax.set_ylabel("y [m]")
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return state
