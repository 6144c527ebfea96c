"""``lola launch --viewer``: MuJoCo's viewer opens on a virtual display, draws the robot, closes.

Each test starts its own Xvfb on a free display (``-displayfd``) whose screen is a file in XWD
format (``-fbdir``), so the screenshots need no other X tool. While the launch runs the screen is
read a few times a second: the viewer's window must show a scene (the pixels vary), the robot in
it (pixels of its blue-grey among the world's neutral greys), changing as it walks; the launch must
exit 0 without a Python error, and afterwards the screen is black again (the window was closed).
Without Xvfb (Debian's package ``xvfb``; deploy/test installs it where it can) the tests skip.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
XVFB = shutil.which("Xvfb")
#: a window drawing a lit floor and the robot: far more varied than the black root window
MIN_STD = 15.0
MIN_ROBOT_PIXELS = 500  # the robot seen whole in a 640 x 480 window covers a few thousand


def read_xwd(path: Path) -> np.ndarray:
    """An XWD file of a 24-bit TrueColor screen (Xvfb's -fbdir) as an H x W x 3 RGB array."""
    b = path.read_bytes()
    h = struct.unpack(">25I", b[:100])
    header_size, width, height = h[0], h[4], h[5]
    byte_order, bits_per_pixel, bytes_per_line, ncolors = h[7], h[11], h[12], h[19]
    assert bits_per_pixel == 32, bits_per_pixel
    off = header_size + 12 * ncolors
    px = np.frombuffer(b, np.uint8, bytes_per_line * height, off).reshape(height, bytes_per_line)
    px = px[:, : 4 * width].reshape(height, width, 4)
    return px[..., [2, 1, 0]] if byte_order == 0 else px[..., [1, 2, 3]]


@pytest.fixture
def display(tmp_path):
    """(DISPLAY, the screen's XWD file) of an Xvfb started for the test."""
    if XVFB is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb)")
    fb = tmp_path / "fb"
    fb.mkdir()
    r, w = os.pipe()
    proc = subprocess.Popen(
        [XVFB, "-displayfd", str(w), "-screen", "0", "1280x720x24", "-fbdir", str(fb)]
        + ["-nolisten", "tcp"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(w)
    try:
        with os.fdopen(r) as f:
            number = f.readline().strip()  # written once the server accepts connections
        if not number:
            pytest.skip("Xvfb did not start")
        yield f":{number}", fb / "Xvfb_screen0"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _watch(display, tmp_path, *launch_args: str, timeout: float = 300.0):
    """Run ``lola launch ... --viewer 10`` on ``display``; (result, screenshots while it ran)."""
    disp, screen = display
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DISPLAY": disp}
    env.pop("WAYLAND_DISPLAY", None)
    env.pop("MUJOCO_GL", None)
    cmd = [sys.executable, "-m", "deploy.cli", "launch", *launch_args]
    cmd += ["--viewer", "10", "--record", str(tmp_path / "run.mcap")]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    shots = []
    end = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < end:
        time.sleep(0.25)
        shots.append(read_xwd(screen).astype(np.int16))
    try:
        out, err = proc.communicate(timeout=max(1.0, end - time.monotonic()))
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err, shots, read_xwd(screen)


def robot_pixels(shot: np.ndarray) -> int:
    """Pixels of the robot's colour: its geoms are a slightly blue grey (0.7, 0.7, 0.75), the
    floor, the sky and the black root window neutral greys."""
    return int(np.sum(shot[..., 2] - shot[..., 0] >= 6))


def _check(code, out, err, shots, after, tmp_path):
    assert code == 0, err[-3000:]
    assert "Traceback" not in err and "X Error" not in err, err[-3000:]
    drawn = [s for s in shots if s.std() > MIN_STD]
    assert len(drawn) >= 2, f"the viewer drew nothing: stds {[round(s.std(), 1) for s in shots]}"
    counts = [robot_pixels(s) for s in drawn]
    with_robot = [s for s, n in zip(drawn, counts) if n >= MIN_ROBOT_PIXELS]
    assert len(with_robot) >= 2, f"no robot in the viewer's window: robot pixels {counts}"
    # the robot walks (the camera follows it): the picture changes while it is shown
    assert np.abs(with_robot[-1] - with_robot[0]).mean() > 0.5
    from PIL import Image

    best = max(with_robot, key=robot_pixels)
    Image.fromarray(best.astype(np.uint8)).save(tmp_path / "viewer.png")
    # closed: the root window is black again
    assert after.std() < 1.0 and after.mean() < 5.0, (after.std(), after.mean())


def test_viewer_in_lockstep(display, tmp_path):
    """The one-process lockstep run, paced to real time while watched: 3 s of flat walking."""
    _check(*_watch(display, tmp_path, "flat", "--mode", "lockstep", "--duration", "3"), tmp_path)


def test_viewer_in_the_realtime_group(display, tmp_path):
    """The simulator's process of the realtime group opens it (a thread beside its loop)."""
    _check(*_watch(display, tmp_path, "flat", "--duration", "3"), tmp_path)


def test_viewer_without_a_display_is_refused(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(ROOT)
    res = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "launch", "flat", "--mode", "lockstep", "--viewer"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.startswith("lola launch: --viewer needs a display"), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_display_that_does_not_open_is_one_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DISPLAY": ":4711"}
    env.pop("WAYLAND_DISPLAY", None)
    args = ["launch", "flat", "--mode", "lockstep", "--duration", "1", "--viewer"]
    res = subprocess.run(
        [sys.executable, "-m", "deploy.cli", *args, "--record", str(tmp_path / "r.mcap")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("lola launch: --viewer: cannot open MuJoCo's viewer: GLFW could not")
    assert ":4711" in lines[0]
