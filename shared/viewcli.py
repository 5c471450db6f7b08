"""`nashteam view [--save run.gif|run.mp4|DIR] [--duration S]`: draw the team live from Zenoh.

Draws the office (sectors with clutter, furniture, doors as the world reports them),
every robot with its heading and its 8 range rays (from its scans), its trail, its
current operator (from its status) and the visited sectors (from the stages). With a
display a matplotlib window opens; without one (or with `--save`) frames are written:
a GIF (pillow), an MP4 (ffmpeg, if installed) or one PNG per frame into a folder.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from shared import keys
from shared.errors import UsageError
from shared.messages import DecodeError, DoorState, Pose, Scan, Stage, Status, decode
from shared.transport import Inbox, add_zenoh_args, open_session, zenoh_args

__all__ = ["configure", "run"]

_RAY_ANGLES = [i * 2 * math.pi / 8 for i in range(8)]  # counter-clockwise from the heading


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default=None,
                   help="world name or file (default: the one the coordinator or worldsim names)")
    p.add_argument("--save", default=None, metavar="OUT",
                   help="write frames: OUT.gif, OUT.mp4 or a folder for PNGs (needed without a display)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C or the run's end + 1 s)")
    p.add_argument("--fps", type=float, default=4.0, help="frames per second (default 4)")
    add_zenoh_args(p)


class _Scene:
    """What the viewer knows, updated from samples in the drawing loop."""

    def __init__(self, team: str):
        self.team = team
        self.poses: dict[int, Pose] = {}
        self.scans: dict[int, Scan] = {}
        self.actions: dict[int, str] = {}
        self.trails: dict[int, list[tuple[float, float]]] = {}
        self.visited: set[str] = set()
        self.stage = ""
        self.doors: dict[str, bool] = {}
        self.ended = ""

    def take(self, tag: str, s) -> None:
        data = s.payload.to_bytes()
        try:
            if tag == "pose":
                p = decode(data, Pose)
                self.poses[p.robot] = p
                tr = self.trails.setdefault(p.robot, [])
                if not tr or math.hypot(tr[-1][0] - p.x, tr[-1][1] - p.y) > 0.05:
                    tr.append((p.x, p.y))
            elif tag == "scan":
                sc = decode(data, Scan)
                self.scans[sc.robot] = sc
            elif tag == "status":
                st = decode(data, Status)
                self.actions[st.robot] = st.action
                self.visited |= set(st.visited)
            elif tag == "stage":
                from shared.stage import StageInput

                m = decode(data, Stage)
                self.stage = f"{m.epoch}:{m.stage} ({m.reason})"
                self.visited |= set(StageInput.decode(m.input).visited)
            elif tag == "door":
                d = decode(data, DoorState)
                self.doors[d.door] = d.open
            elif tag == "end":
                self.ended = "ended"
        except (DecodeError, ValueError):
            pass


def _world_name(session, team: str) -> str | None:
    import msgpack
    from zenoh.handlers import FifoChannel

    for key in (keys.world_state(team), keys.state(team)):
        for r in session.get(key, FifoChannel(8), timeout=2.0):
            ok = getattr(r, "ok", None)
            if ok is not None:
                try:
                    snap = msgpack.unpackb(ok.payload.to_bytes(), raw=False, strict_map_key=False)
                except Exception:  # a garbled reply: try the next source
                    continue
                if isinstance(snap, dict) and isinstance(snap.get("world"), str):
                    return snap["world"]
    return None


def _boxes_and_doors(session, team: str) -> tuple[list, dict]:
    import msgpack
    from zenoh.handlers import FifoChannel

    for r in session.get(keys.world_state(team), FifoChannel(8), timeout=2.0):
        ok = getattr(r, "ok", None)
        if ok is not None:
            try:
                snap = msgpack.unpackb(ok.payload.to_bytes(), raw=False, strict_map_key=False)
                boxes = [tuple(float(v) for v in b[1:5]) for b in snap.get("boxes", [])]
                return boxes, {str(k): bool(v) for k, v in (snap.get("doors") or {}).items()}
            except Exception:  # a reply without furniture: draw without it
                pass
    return [], {}


def _draw(ax, world, scene: _Scene, boxes, title_extra: str) -> None:
    from matplotlib.patches import Circle, Rectangle

    from shared.report import COLOURS, draw_office

    ax.clear()
    draw_office(ax, world, scene.doors, boxes)
    for s in world.sectors:
        if s.id in scene.visited:
            ax.add_patch(Rectangle((s.xmin, s.ymin), s.xmax - s.xmin, s.ymax - s.ymin,
                                   facecolor=(0.2, 0.6, 0.2, 0.12), edgecolor="none", zorder=1.5))
    for i, rid in enumerate(sorted(scene.poses)):
        c = COLOURS[i % len(COLOURS)]
        p = scene.poses[rid]
        tr = scene.trails.get(rid, [])
        if len(tr) > 1:
            ax.plot([q[0] for q in tr], [q[1] for q in tr], "-", color=c, lw=1.2, alpha=0.6,
                    zorder=4)
        sc = scene.scans.get(rid)
        if sc is not None:
            for a, rng in zip(_RAY_ANGLES, sc.ranges):
                ang = sc.theta + a
                ax.plot([sc.x, sc.x + rng * math.cos(ang)], [sc.y, sc.y + rng * math.sin(ang)],
                        "-", color=c, lw=0.6, alpha=0.5, zorder=5)
        rad = world.params.robot_diameter / 2
        ax.add_patch(Circle((p.x, p.y), rad, facecolor=c, edgecolor="black", zorder=7))
        ax.plot([p.x, p.x + rad * math.cos(p.theta)], [p.y, p.y + rad * math.sin(p.theta)],
                "-", color="white", lw=1.5, zorder=8)
        ax.annotate(f"R{rid} {scene.actions.get(rid, '')}", (p.x, p.y), xytext=(8, 8),
                    textcoords="offset points", fontsize=8, color=c, zorder=9,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec=c, alpha=0.8))
    t = max((p.t for p in scene.poses.values()), default=0.0)
    ax.set_title(f"{world.name}  t={t:.1f} s  stage {scene.stage or '-'}  visited "
                 f"{len(scene.visited & set(world.goal))}/{len(world.goal)} {scene.ended}"
                 f"{title_extra}", fontsize=10)


def run(args: argparse.Namespace) -> int:
    try:
        import matplotlib
    except ImportError:
        raise UsageError("nashteam view needs matplotlib: pip install 'nashteam[plot]'") from None
    from shared.runtime import stop_event
    from shared.worldfile import load_world

    z = zenoh_args(args)  # raises UsageError
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    save = Path(args.save) if args.save else None
    if save is None and not display:
        raise UsageError("no display here: use --save run.gif (or run.mp4, or a folder for PNGs)")
    if save is not None:
        matplotlib.use("Agg", force=True)
        from matplotlib import animation
        if save.suffix.lower() == ".mp4" and not animation.FFMpegWriter.isAvailable():
            raise UsageError("writing .mp4 needs ffmpeg; use --save run.gif or a folder")
        if save.suffix.lower() not in (".gif", ".mp4"):
            save.mkdir(parents=True, exist_ok=True)
    import matplotlib.pyplot as plt

    stop = stop_event()
    team = z.team
    frames: list = []
    with open_session(z) as session:
        inbox = Inbox()
        subs = [session.declare_subscriber(k, inbox.sink(tag)) for k, tag in (
            (keys.all_poses(team), "pose"), (keys.all_scans(team), "scan"),
            (keys.all_status(team), "status"), (keys.stage(team), "stage"),
            (keys.all_doors(team), "door"), (keys.end(team), "end"))]
        name = args.world
        deadline = time.monotonic() + 15.0
        while name is None and time.monotonic() < deadline and not stop.is_set():
            name = _world_name(session, team)  # the team may not be up yet
            if name is None:
                stop.wait(0.5)
        if name is None:
            for s in subs:
                s.undeclare()
            raise UsageError("no coordinator or worldsim answered with its world: pass --world")
        world = load_world(name)
        boxes, doors = _boxes_and_doors(session, team)
        scene = _Scene(team)
        scene.doors.update(doors)
        w, h = world.width, world.height
        fig, ax = plt.subplots(figsize=(10, 10 * h / w + 0.6), dpi=80)
        if save is None:
            plt.ion()
            plt.show(block=False)
        t0 = time.monotonic()
        period = 1.0 / max(args.fps, 0.1)
        end_seen = None
        n = 0
        try:
            while not stop.is_set():
                now = time.monotonic()
                if args.duration and now - t0 >= args.duration:
                    break
                if end_seen is not None and now - end_seen > 1.0 and not args.duration:
                    break
                inbox.wait(period)
                for tag, smp in inbox.drain():
                    scene.take(tag, smp)
                if scene.ended and end_seen is None:
                    end_seen = now
                _draw(ax, world, scene, boxes, "")
                fig.tight_layout()
                if save is None:
                    fig.canvas.draw_idle()
                    plt.pause(0.001)
                    if not plt.fignum_exists(fig.number):
                        break
                elif save.suffix.lower() in (".gif", ".mp4"):
                    fig.canvas.draw()
                    frames.append(_grab(fig))
                else:
                    fig.savefig(save / f"frame-{n:05d}.png")
                n += 1
                rest = period - (time.monotonic() - now)
                if rest > 0:
                    stop.wait(rest)
        finally:
            for s in subs:
                s.undeclare()
    if save is not None and save.suffix.lower() in (".gif", ".mp4") and frames:
        _write_movie(frames, save, args.fps)
    plt.close(fig)
    if save is not None:
        print(f"wrote {n} frames to {save}", flush=True)
    return 0


def _grab(fig):
    import numpy as np

    buf = np.asarray(fig.canvas.buffer_rgba())
    return buf[:, :, :3].copy()


def _write_movie(frames, path: Path, fps: float) -> None:
    if path.suffix.lower() == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], loop=0,
                     duration=max(20, int(1000 / fps)))
        return
    import matplotlib.pyplot as plt
    from matplotlib import animation

    h, w = frames[0].shape[:2]
    fig = plt.figure(figsize=(w / 80, h / 80), dpi=80)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.axis("off")
    im = ax.imshow(frames[0])
    writer = animation.FFMpegWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=80):
        for f in frames:
            im.set_data(f)
            writer.grab_frame()
    plt.close(fig)
