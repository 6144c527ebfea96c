"""PNG plots of a recorded run (``lola report RUN.mcap --out DIR``).

- ``feet.png``: x, y, z of both soles over time, ideal (the plan, dashed) against measured
  (the controller's estimate from its sensors, solid);
- ``com_zmp.png``: top view of the CoM (reference, estimate) and the ZMP (reference, measured by
  the F/T sensors) against the support polygons of every foothold;
- ``rca.png``: like the paper's Fig. 4, z_F and y_F of both feet, ideal (dashed) and as modified
  by the RCA (solid): the swinging foot's reference plus e_F = w1_F - w0_F;
- ``timing.png``: histograms and time series of the controller's compute time and wake latency.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deploy.report.build import load_run

SUPPORT_X = (-0.07, 0.19)  # the sole's support rectangle in its TCP frame (m)
SUPPORT_Y = (-0.06, 0.06)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rect(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    pts = [
        (SUPPORT_X[0], SUPPORT_Y[0]),
        (SUPPORT_X[1], SUPPORT_Y[0]),
        (SUPPORT_X[1], SUPPORT_Y[1]),
        (SUPPORT_X[0], SUPPORT_Y[1]),
        (SUPPORT_X[0], SUPPORT_Y[0]),
    ]
    return np.array([(x + c * px - s * py, y + s * px + c * py) for px, py in pts])


def write_plots(recording: str | Path, out: str | Path) -> list[Path]:
    plt = _plt()
    run = load_run(recording)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tel = run.telemetry
    files: list[Path] = []
    t = tel.get("t_cycle")
    if t is None or t.size == 0:
        return files
    name = run.info.get("scenario", "run")

    if "r_ref" in tel:
        fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
        for i, (ax, lab) in enumerate(zip(axes, ("x", "y", "z"))):
            for side, color in (("r", "k"), ("l", "g")):
                ax.plot(t, tel[f"{side}_ref"][:, i], "--", color=color, lw=1, label=f"{side} ideal")
                ax.plot(
                    t,
                    tel[f"{side}_est"][:, i],
                    "-",
                    color=color,
                    lw=1,
                    alpha=0.7,
                    label=f"{side} measured",
                )
            ax.set_ylabel(f"{lab}_F (m)")
            ax.grid(alpha=0.3)
        axes[0].legend(ncol=4, fontsize=8)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"{name}: sole positions, ideal (dashed) vs measured (solid)")
        files.append(_save(fig, out / "feet.png"))

    if "com_ref" in tel:
        fig, ax = plt.subplots(figsize=(12, 4.5))
        for p in run.plans:
            for side, color in (("right", "k"), ("left", "g")):
                x, y, _, _, _, yaw = p["feet_start" if p is run.plans[0] else "feet_end"][side]
                r = _rect(x, y, yaw)
                ax.plot(r[:, 0], r[:, 1], "-", color=color, lw=0.6, alpha=0.5)
        ax.plot(tel["com_ref"][:, 0], tel["com_ref"][:, 1], "b--", lw=1, label="CoM reference")
        ax.plot(
            tel["com_est"][:, 0], tel["com_est"][:, 1], "b-", lw=1, alpha=0.6, label="CoM estimate"
        )
        ax.plot(tel["zmp_ref"][:, 0], tel["zmp_ref"][:, 1], "r--", lw=1, label="ZMP reference")
        ax.plot(
            tel["zmp_meas"][:, 0],
            tel["zmp_meas"][:, 1],
            "r-",
            lw=0.6,
            alpha=0.5,
            label="ZMP measured (F/T)",
        )
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{name}: CoM and ZMP against the support polygons (black right, green left)")
        files.append(_save(fig, out / "com_zmp.png"))

    if "e_F" in tel and "support" in tel and "r_ref" in tel:
        fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
        support = tel["support"]
        for side, swinging, color in (("r", 2, "k"), ("l", 1, "g")):
            ideal = tel[f"{side}_ref"]
            mod = ideal + np.where((support == swinging)[:, None], tel["e_F"][:, :3], 0.0)
            for ax, i, lab in ((axes[0], 2, "z_F"), (axes[1], 1, "y_F")):
                ax.plot(t, ideal[:, i], "--", color=color, lw=1)
                ax.plot(t, mod[:, i], "-", color=color, lw=1, label=f"{side} foot")
                ax.set_ylabel(f"{lab} (m)")
                ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[1].set_xlabel("t (s)")
        fig.suptitle(
            f"{name}: swing-foot references, ideal (dashed) and modified by the RCA (solid)"
        )
        files.append(_save(fig, out / "rca.png"))

    if "compute.total" in tel:
        fig, axes = plt.subplots(2, 2, figsize=(11, 6))
        comp = tel["compute.total"] * 1e6
        wake = tel.get("wake_latency", np.zeros_like(comp)) * 1e6
        axes[0, 0].hist(comp, bins=100, color="tab:blue")
        axes[0, 0].set_xlabel("compute (us)")
        axes[0, 1].plot(t, comp, lw=0.5)
        axes[0, 1].set_ylabel("compute (us)")
        axes[1, 0].hist(wake, bins=100, color="tab:orange")
        axes[1, 0].set_xlabel("wake latency (us)")
        axes[1, 1].plot(t, wake, lw=0.5, color="tab:orange")
        axes[1, 1].set_ylabel("wake latency (us)")
        for ax in axes.ravel():
            ax.grid(alpha=0.3)
        fig.suptitle(f"{name}: controller timing ({run.info.get('mode', '?')})")
        files.append(_save(fig, out / "timing.png"))
    return files


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
