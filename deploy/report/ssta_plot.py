"""The paper's Fig. 3 from a recorded run: the adapted step sequence seen from above.

``write_top_view(run_plans, obstacles, path)`` draws, from the recorded ``lola/plan/step``
messages (plain dicts) and obstacle items (``{"id", "parts": [{"type", "points", "radius"}]}`` as
in ``lola/env/obstacles``):
- top (x-y): every foothold as its sole rectangle (x in [-0.08, 0.205], y in [-0.065, 0.065]
  about the TCP), left foot green, right foot black; the swing foot's TCP path of every step
  (dashed), sampled from the message's swing polynomials; each obstacle's bounding box from its
  SSVs (red, solid) and the same box grown by the SSTA's foothold margin (red, dotted);
- side (x-z): the swing paths' heights over x with the boxes' heights, so that "over" shows.

The polynomials are evaluated from the message itself (knots t, coefficients in s = (t - t_i)/h_i),
not through the planner's classes, so the figure shows what was sent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from planner.obstacle_boxes import obstacle_box
from planner.ssta import SSTALimits
from rt_core.model.ssv_model import SSV
from rt_core.walking.step_sequence import SOLE_HALF_WIDTH, SOLE_HEEL, SOLE_TOE

COLOR = {"left": "g", "right": "k"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sole_outline(pose: Sequence[float]) -> np.ndarray:
    """(5, 2) closed outline of the sole at pose (x, y, z, roll, pitch, yaw), world frame."""
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[5])
    c, s = np.cos(yaw), np.sin(yaw)
    pts = [
        (SOLE_HEEL, -SOLE_HALF_WIDTH),
        (SOLE_TOE, -SOLE_HALF_WIDTH),
        (SOLE_TOE, SOLE_HALF_WIDTH),
        (SOLE_HEEL, SOLE_HALF_WIDTH),
        (SOLE_HEEL, -SOLE_HALF_WIDTH),
    ]
    return np.array([(x + c * px - s * py, y + s * px + c * py) for px, py in pts])


def sample_curve(curve: Mapping[str, Any], times: np.ndarray) -> np.ndarray:
    """Values of one message curve {"t", "coef", "end"} at ``times`` (held outside its knots)."""
    t = np.asarray(curve["t"], dtype=float)
    coef = np.asarray(curve["coef"], dtype=float)
    ts = np.clip(np.asarray(times, dtype=float), t[0], t[-1])
    i = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 2)
    s = (ts - t[i]) / (t[i + 1] - t[i])
    c = coef[i]
    out = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * (c[:, 3] + s * (c[:, 4] + s * c[:, 5]))))
    out[ts >= t[-1]] = float(curve["end"][0])
    return out


def swing_path(plan: Mapping[str, Any], n: int = 120) -> np.ndarray | None:
    """(n, 3) TCP x, y, z of the swing foot over the step, or None for a step without swing."""
    sw = plan.get("swing_traj")
    if not sw:
        return None
    ts = np.linspace(float(plan["t_liftoff"]), float(plan["t_touchdown"]), n)
    return np.column_stack([sample_curve(sw[c], ts) for c in ("x", "y", "z")])


def obstacle_boxes_world(obstacles: Sequence[Mapping[str, Any]]):
    """World-frame boxes of obstacle items {"id", "parts"} (a later item replaces one of its id)."""
    boxes = {}
    for k, o in enumerate(obstacles):
        if not isinstance(o, Mapping) or "parts" not in o:
            raise ValueError(f"obstacles[{k}]: must be a map with 'id' and 'parts'")
        ssvs = [SSV(p["type"], p["points"], float(p["radius"])) for p in o["parts"]]
        if not ssvs:
            raise ValueError(f"obstacles[{k}] ({o.get('id')!r}): has no parts")
        oid = str(o.get("id", f"obstacle {k}"))
        boxes[oid] = obstacle_box(oid, ssvs)
    return list(boxes.values())


def write_top_view(
    run_plans: list[dict],
    obstacles: list[dict],
    path: str | Path,
    margin: float | None = None,
    title: str = "",
) -> Path:
    """Draw Fig. 3 (module docstring) into ``path`` (PNG); returns the path."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = SSTALimits().foothold_margin if margin is None else float(margin)
    fig, (ax, side) = plt.subplots(
        2, 1, figsize=(12, 7.5), gridspec_kw={"height_ratios": [2.2, 1]}, sharex=True
    )
    seen: set[tuple[str, tuple[float, ...]]] = set()
    for plan in sorted(
        run_plans, key=lambda p: (float(p.get("t_start", 0.0)), int(p.get("index", 0)))
    ):
        for which in ("feet_start", "feet_end"):
            for name, pose in plan.get(which, {}).items():
                key = (
                    name,
                    tuple(round(float(v), 6) for v in pose[:2]) + (round(float(pose[5]), 6),),
                )
                if key in seen:
                    continue
                seen.add(key)
                o = sole_outline(pose)
                ax.fill(o[:, 0], o[:, 1], color=COLOR.get(name, "b"), alpha=0.25, lw=0)
                ax.plot(o[:, 0], o[:, 1], "-", color=COLOR.get(name, "b"), lw=1.2)
        p = swing_path(plan)
        if p is not None:
            color = COLOR.get(plan.get("swing"), "b")
            ax.plot(p[:, 0], p[:, 1], "--", color=color, lw=1)
            side.plot(p[:, 0], p[:, 2], "--", color=color, lw=1)
        for d in plan.get("ssta", []) or []:
            if (
                p is not None
                and d.get("decision") != "too_large"
                and (d.get("left") != "none" or d.get("right") != "none")
            ):
                k = int(np.argmax(p[:, 2]))
                ax.annotate(
                    f"{d['obstacle']}: {d['left'] if d['left'] != 'none' else d['right']}",
                    (p[k, 0], p[k, 1]),
                    fontsize=7,
                    color="r",
                    textcoords="offset points",
                    xytext=(4, 4),
                )
    for b in obstacle_boxes_world(obstacles):
        c = b.corners_world()
        c = np.vstack([c, c[:1]])
        ax.plot(c[:, 0], c[:, 1], "r-", lw=1.5)
        g = b.inflated(m).corners_world()
        g = np.vstack([g, g[:1]])
        ax.plot(g[:, 0], g[:, 1], "r:", lw=1)
        ax.annotate(b.label, (b.x1, b.y1), fontsize=8, color="r")
        side.fill_between([b.x0, b.x1], [b.z0, b.z0], [b.z1, b.z1], color="r", alpha=0.3, lw=0)
        side.plot([b.x0, b.x0, b.x1, b.x1], [b.z0, b.z1, b.z1, b.z0], "r-", lw=1)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.plot([], [], "g-", label="left foothold")
    ax.plot([], [], "k-", label="right foothold")
    ax.plot([], [], "r-", label="obstacle bounding box")
    ax.plot([], [], "r:", label=f"+ foothold margin {m:.3f} m")
    ax.plot([], [], "--", color="0.4", label="swing TCP path")
    ax.legend(fontsize=8, loc="upper left", ncol=3)
    ax.set_title(title or "SSTA: adapted step sequence (Fig. 3)")
    side.set_xlabel("x (m)")
    side.set_ylabel("z (m)")
    side.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
