"""Draw the team live from Zenoh (`nashteam view`).

Draws the office (sectors with clutter, furniture, doors as the world reports them),
every robot with its heading and its 8 range rays (from its scans), its trail, its
current operator (from its status) and the visited sectors (from the stages). With a
display a matplotlib window opens; without one (or with `--save`) frames are written:
a GIF (pillow), an MP4 (ffmpeg, if installed) or one PNG per frame into a folder.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from shared.wire import keys
from shared.errors import UsageError
from shared.wire.messages import DecodeError, DoorState, Pose, Scan, Stage, Status, decode
from shared.wire.transport import Inbox

__all__ = ["backend", "show"]

_RAY_ANGLES = [i * 2 * math.pi / 8 for i in range(8)]  # counter-clockwise from the heading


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
                from shared.core.stage import StageInput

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

    from shared.tools.report import COLOURS, draw_office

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


def backend(save: Path | None, display: bool) -> None:
    """Choose matplotlib's backend for a window or for frames; UsageError if neither can work."""
    try:
        import matplotlib
    except ImportError:
        raise UsageError("nashteam view needs matplotlib: pip install 'nashteam[plot]'") from None
    if save is None and not display:
        raise UsageError("no display here: use --save run.gif (or run.mp4, or a folder for PNGs)")
    if save is None:
        return
    matplotlib.use("Agg", force=True)
    from matplotlib import animation

    if save.suffix.lower() == ".mp4" and not animation.FFMpegWriter.isAvailable():
        raise UsageError("writing .mp4 needs ffmpeg; use --save run.gif or a folder")
    if save.suffix.lower() not in (".gif", ".mp4"):
        save.mkdir(parents=True, exist_ok=True)


def _wait_world(session, team: str, name: str | None, stop) -> str:
    deadline = time.monotonic() + 15.0
    while name is None and time.monotonic() < deadline and not stop.is_set():
        name = _world_name(session, team)  # the team may not be up yet
        if name is None:
            stop.wait(0.5)
    if name is None:
        raise UsageError("no coordinator or worldsim answered with its world: pass --world")
    return name


def show(session, team: str, world_name: str | None, save: Path | None, *, duration: float,
         fps: float, stop) -> int:
    """Draw the team until `stop`, `duration` or a second after the run's end."""
    from shared.core.worldfile import load_world

    inbox = Inbox()
    subs = [session.declare_subscriber(k, inbox.sink(tag)) for k, tag in (
        (keys.all_poses(team), "pose"), (keys.all_scans(team), "scan"),
        (keys.all_status(team), "status"), (keys.stage(team), "stage"),
        (keys.all_doors(team), "door"), (keys.end(team), "end"))]
    try:
        world = load_world(_wait_world(session, team, world_name, stop))
        boxes, doors = _boxes_and_doors(session, team)
        scene = _Scene(team)
        scene.doors.update(doors)
        frames = _Frames(world, save, fps)
        _loop(inbox, scene, frames, boxes, duration, stop)
    finally:
        for s in subs:
            s.undeclare()
    frames.close()
    return 0


def _loop(inbox: Inbox, scene: _Scene, frames: "_Frames", boxes, duration: float, stop) -> None:
    t0 = time.monotonic()
    end_seen = None
    while not stop.is_set():
        now = time.monotonic()
        if duration and now - t0 >= duration:
            break
        if end_seen is not None and now - end_seen > 1.0 and not duration:
            break
        inbox.wait(frames.period)
        for tag, smp in inbox.drain():
            scene.take(tag, smp)
        if scene.ended and end_seen is None:
            end_seen = now
        if not frames.draw(scene, boxes):
            break
        rest = frames.period - (time.monotonic() - now)
        if rest > 0:
            stop.wait(rest)


class _Frames:
    """Where frames go: a live window, a movie (GIF/MP4) or a folder of PNGs."""

    def __init__(self, world, save: Path | None, fps: float):
        import matplotlib.pyplot as plt

        self.world, self.save, self.fps = world, save, fps
        self.period = 1.0 / max(fps, 0.1)
        self.movie = save is not None and save.suffix.lower() in (".gif", ".mp4")
        self.images: list = []
        self.n = 0
        w, h = world.width, world.height
        self.fig, self.ax = plt.subplots(figsize=(10, 10 * h / w + 0.6), dpi=80)
        if save is None:
            plt.ion()
            plt.show(block=False)

    def draw(self, scene: _Scene, boxes) -> bool:
        """Draw one frame; False when the window was closed."""
        import matplotlib.pyplot as plt

        _draw(self.ax, self.world, scene, boxes, "")
        self.fig.tight_layout()
        if self.save is None:
            self.fig.canvas.draw_idle()
            plt.pause(0.001)
            if not plt.fignum_exists(self.fig.number):
                return False
        elif self.movie:
            self.fig.canvas.draw()
            self.images.append(_grab(self.fig))
        else:
            self.fig.savefig(self.save / f"frame-{self.n:05d}.png")
        self.n += 1
        return True

    def close(self) -> None:
        import matplotlib.pyplot as plt

        if self.movie and self.images:
            _write_movie(self.images, self.save, self.fps)
        plt.close(self.fig)
        if self.save is not None:
            print(f"wrote {self.n} frames to {self.save}", flush=True)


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
