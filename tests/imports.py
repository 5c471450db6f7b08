"""What a fresh interpreter has imported after running some code: the light-process
checks (an agent without scipy, a process that does not record without mcap, ...)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def modules_after(code: str) -> set[str]:
    """Every module name in sys.modules after `code` ran in a new interpreter (at the
    repository root); the code's own failure fails the caller with its stderr."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport json as _j, sys as _s\n"
                          "print(_j.dumps(sorted(_s.modules)))"],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.splitlines()[-1]))
