"""``lola launch --video``: the run rendered offscreen (CPU), checked by decoding the file.

A 1.5 s lockstep run of exp2 (the prism stands 1.2 m ahead from the start) at 30 frames/s:
the MP4 must hold about 45 frames of the configured size, the robot must be drawn (the frames
are not the empty floor: they change as it moves), and the obstacle's SSV must be drawn in its
translucent green over the scene (pixels with green clearly above red and blue).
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
    assert (w, h) == (640, 360)
    # the robot moves (it starts walking at t = 0): first and last frames differ clearly
    assert np.abs(frames[-1] - frames[0]).mean() > 1.0
    # the prism's triangle SSV, translucent green (0.2, 0.8, 0.3): green well above red and blue
    f = frames[len(frames) // 2]
    greenish = (f[..., 1] > f[..., 0] + 40) & (f[..., 1] > f[..., 2] + 40)
    assert greenish.sum() > 200, greenish.sum()
