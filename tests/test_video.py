"""``lola launch --video``: the run rendered offscreen (CPU), checked by decoding the file.

A 1.5 s lockstep run of exp2 (the prism stands 1.2 m ahead from the start) at 30 frames/s: the MP4
must hold about 45 frames of 1280 x 720; the robot must be drawn (the frames change as it moves);
the sky, not black, above the floor; the floor a checker (light and dark squares); the planned
footholds (red and blue); the obstacle's SSV in translucent green over the scene, and the prism
itself, orange, seen through it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")

ROOT = Path(__file__).resolve().parents[1]


def test_video_renders_the_robot_and_the_obstacle_ssvs(tmp_path):
    out = tmp_path / "run.mp4"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.setdefault("MUJOCO_GL", "egl")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "deploy.cli",
            "launch",
            "exp2",
            "--mode",
            "lockstep",
            "--duration",
            "1.5",
            "--record",
            str(tmp_path / "run.mcap"),
            "--video",
            str(out),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    if res.returncode != 0 and ("EGL" in res.stderr or "GL" in res.stderr.split("Error")[-1][:200]):
        pytest.skip(f"no offscreen GL here: {res.stderr[-300:]}")
    assert res.returncode == 0, res.stderr[-2000:]
    with av.open(str(out)) as c:
        frames = [f.to_ndarray(format="rgb24").astype(int) for f in c.decode(video=0)]
    assert 40 <= len(frames) <= 50, len(frames)
    h, w, _ = frames[0].shape
    assert (w, h) == (1280, 720)
    # the robot moves (it starts walking at t = 0): first and last frames differ clearly
    assert np.abs(frames[-1] - frames[0]).mean() > 1.0
    f = frames[len(frames) // 2]
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    # no black band: the top rows are the sky
    assert f[: h // 20].mean() > 100, f[: h // 20].mean()
    # the checker: the floor in the lower quarter has light and dark squares, each a good share
    floor = f[3 * h // 4 :].mean(axis=2)
    light, dark = (floor > 190).mean(), (floor < 170).mean()
    assert light > 0.2 and dark > 0.2, (light, dark)
    # the footholds: saturated red and blue patches
    red = (r > g + 80) & (r > b + 80) & (abs(g - b) < 40)
    blue = (b > r + 80) & (b > g + 50)
    assert red.sum() > 300 and blue.sum() > 300, (red.sum(), blue.sum())
    # the prism's triangle SSV, translucent green (0.2, 0.85, 0.35): green above red and blue
    greenish = (g > r + 20) & (g > b + 15)
    assert greenish.sum() > 200, greenish.sum()
    # the prism itself (orange) through it: red over green over blue
    orange = (r > g + 40) & (g > b + 30)
    assert orange.sum() > 100, orange.sum()
