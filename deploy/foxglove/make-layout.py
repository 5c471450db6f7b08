#!/usr/bin/env python3
"""Write the Foxglove layout for nashteam's channels (deploy/foxglove/nashteam-layout.json).

Built with foxglove-sdk's own layout types (foxglove.layouts), so the file is what the
Foxglove app imports: a top-down 3D view of the `office` frame with the office scene, the
robots, their trails, poses and laser scans; the stage and operator log; distance and
energy per robot; each robot's operator over time; the team's stage and visited set.

    python deploy/foxglove/make-layout.py [--robots 3] [-o deploy/foxglove/nashteam-layout.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
           "#bcbd22", "#17becf", "#7f7f7f")  # robot i as in the reports (tab10)


def _three_d(fl, robots: range):
    topics = {"/office": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
              "/robots": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}
    for r in robots:
        c = COLOURS[(r - 1) % len(COLOURS)]
        topics[f"/robot/{r}/trail"] = fl.BaseRendererPosesTopicSettings(
            visible=True, type="line", line_width=0.06, gradient=(c, c))
        topics[f"/robot/{r}/scan"] = fl.BaseRendererLaserScanTopicSettings(
            visible=True, point_size=6, decay_time=0)
        topics[f"/robot/{r}/pose"] = fl.BaseRendererPosesTopicSettings(visible=False)
    return fl.ThreeDeePanel(title="office", config=fl.ThreeDeeConfig(
        follow_tf="office", follow_mode="follow-none", topics=topics,
        camera_state=fl.ThreeDeeCameraState(perspective=False, distance=22, phi=0,
                                            target=(7.5, 5.0, 0.0), theta_offset=0)))


def _plots(fl, robots: range):
    def series(field: str):
        return [fl.PlotSeries(value=f"/robot/{r}/stats.{field}", label=f"robot {r} {field}",
                              color=COLOURS[(r - 1) % len(COLOURS)], timestamp_method="receiveTime")
                for r in robots]
    return fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=fl.PlotPanel(title="distance [m]", config=fl.PlotConfig(
            paths=series("distance"), show_legend=True))),
        fl.SplitItem(content=fl.PlotPanel(title="energy", config=fl.PlotConfig(
            paths=series("energy"), show_legend=True))),
        fl.SplitItem(content=fl.StateTransitionsPanel(
            title="operators", config=fl.StateTransitionsConfig(paths=[
                fl.StateTransitionsSeries(value=f"/robot/{r}/stats.action", label=f"robot {r}",
                                          timestamp_method="receiveTime")
                for r in robots])))])


def layout(n_robots: int = 3):
    """The layout as foxglove.layouts.Layout."""
    import foxglove.layouts as fl

    robots = range(1, n_robots + 1)
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1.2, content=fl.LogPanel(title="stages and operators",
                                                         config=fl.LogConfig(
                                                             topic_to_render="/log"))),
        fl.SplitItem(proportion=0.8, content=fl.RawMessagesPanel(
            title="team", config=fl.RawMessagesConfig(topic_path="/team"))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2.0, content=_three_d(fl, robots)),
        fl.SplitItem(proportion=1.0, content=_plots(fl, robots)),
        fl.SplitItem(proportion=1.0, content=side),
    ]))


def render(n_robots: int = 3) -> str:
    """The layout file's text (indented JSON, keys sorted, newline-terminated)."""
    return json.dumps(json.loads(layout(n_robots).to_json()), indent=1, sort_keys=True) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("-o", "--out", default=str(HERE / "nashteam-layout.json"))
    args = ap.parse_args()
    Path(args.out).write_text(render(args.robots), encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
