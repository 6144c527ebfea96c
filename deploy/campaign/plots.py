"""The campaign's figures (matplotlib, the optional extra ``plots``), written into ``--out``:

- ``outcome_by_size.png``: every object, its height against its width across its own axis, marked
  by shape and coloured by its scene's outcome;
- ``outcome_by_position.png``: every object, its lateral offset from the path against its height;
- ``clearance.png``: histogram of the scenes' smallest true clearance (scenes with an obstacle in
  the simulator's range), stacked by outcome.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from deploy import extras
from deploy.campaign.classify import OUTCOMES
from deploy.report.build import NO_VALUE

COLOURS = {
    "passed": "tab:green",
    "stopped_safely": "tab:blue",
    "collided": "tab:red",
    "fell": "tab:purple",
    "incomplete": "tab:orange",
    "error": "black",
}
MARKERS = {"box": "s", "prism": "^", "cylinder": "o", "sphere": "*"}
MISSING = "plots skipped: " + extras.text("matplotlib", "the plots")


def available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _objects(summary: dict[str, Any]):
    for r in summary["scenes"]:
        for o in r.get("objects") or []:
            yield r["outcome"], o


def write(summary: dict[str, Any], out: Path) -> list[Path]:
    """Write the figures; the paths written. ImportError when matplotlib is missing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    title = (
        f"campaign seed {summary['seed']}, {summary['n']} scenes, plant {summary['plant']}, "
        f"rca {'on' if summary['rca'] else 'off'}"
    )
    written = []
    for name, x_key, x_label in (
        ("outcome_by_size.png", "width_m", "width across the object (m)"),
        ("outcome_by_position.png", "lateral_m", "lateral offset of the centre, left + (m)"),
    ):
        fig, ax = plt.subplots(figsize=(8, 5))
        seen: set[str] = set()
        for outcome in OUTCOMES:
            for shape, marker in MARKERS.items():
                pts = [
                    (o[x_key], o["height_m"])
                    for oc, o in _objects(summary)
                    if oc == outcome and o["shape"] == shape
                ]
                if not pts:
                    continue
                xs, ys = zip(*pts)
                label = outcome if outcome not in seen else None
                seen.add(outcome)
                ax.scatter(
                    xs, ys, s=22, marker=marker, color=COLOURS[outcome], label=label, alpha=0.7
                )
        if x_key == "lateral_m":
            for y in (-0.175, 0.175):  # the feet lanes' outer edges
                ax.axvline(y, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(x_label)
        ax.set_ylabel("height (m)")
        ax.set_title(
            title + "\n(markers: box square, prism triangle, cylinder circle, sphere star)"
        )
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    data, labels, colours = [], [], []
    for outcome in OUTCOMES:
        vals = [
            1e3 * r["min_true_clearance_m"]
            for r in summary["scenes"]
            if r["outcome"] == outcome and r.get("min_true_clearance_m", NO_VALUE) < NO_VALUE
        ]
        if vals:
            data.append(vals)
            labels.append(f"{outcome} ({len(vals)})")
            colours.append(COLOURS[outcome])
    if data:
        ax.hist(data, bins=40, stacked=True, color=colours, label=labels)
        ax.legend(fontsize=8)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.set_xlabel("smallest true clearance of the scene (mm)")
    ax.set_ylabel("scenes")
    ax.set_title(title)
    fig.tight_layout()
    path = out / "clearance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
