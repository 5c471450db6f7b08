"""The shipped Foxglove layout is the one deploy/foxglove/make-layout.py builds, and it
shows only channels shared.tools.scene writes."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

pytest.importorskip("foxglove.layouts")

ROOT = Path(__file__).resolve().parents[2]
SCENE_TOPICS = re.compile(r"^/(office|robots|tf|log|team|robot/\d+/(pose|trail|scan|stats|operators))$")


def _script():
    spec = importlib.util.spec_from_file_location("make_layout", ROOT / "deploy/foxglove/make-layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _topics(node, out: set[str]) -> set[str]:
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "topics" and isinstance(v, dict):
                out |= set(v)
            elif k in ("value", "topicPath", "topicToRender") and isinstance(v, str):
                out.add(v.split(".", 1)[0])
            else:
                _topics(v, out)
    elif isinstance(node, list):
        for v in node:
            _topics(v, out)
    return out


def test_the_shipped_layout_is_the_generated_one():
    shipped = (ROOT / "deploy/foxglove/nashteam-layout.json").read_text(encoding="utf-8")
    assert shipped == _script().render(3), "run deploy/foxglove/make-layout.py"


def test_the_layout_shows_only_channels_the_scene_writes():
    topics = _topics(json.loads(_script().render(3)), set())
    assert {"/office", "/robots", "/log", "/team", "/robot/3/scan", "/robot/2/stats"} <= topics
    assert all(SCENE_TOPICS.match(t) for t in topics), sorted(topics)
