"""The paper's mission figures (Figs 17-24) for one episode, as PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .evaluate import Trace


def plot_episode(trace: Trace, out: Path, title: str, rotor_limit: float) -> list[Path]:
    """Write trajectory_3d.png, position.png, velocity.png and rotors.png; return paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, NullFormatter

    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(trace.t)
    c, pl = np.asarray(trace.child), np.asarray(trace.platform)
    ref = np.asarray(trace.reference)
    cv, pv = np.asarray(trace.child_v), np.asarray(trace.platform_v)
    rot = np.asarray(trace.rotors)
    paths = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*pl.T, label="platform", color="tab:orange")
    ax.plot(*c.T, label="child", color="tab:blue", lw=1.0)
    if np.isfinite(ref).any():  # drawn over the child's line, which it mostly hugs
        ax.plot(*ref.T, label="MPC reference", color="tab:green", lw=1.4, ls="--", zorder=5)
    ax.scatter(*c[-1], color="red", s=30, label="end point")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    pts = np.vstack([c, pl])  # equal scales: a circle looks like a circle
    centre, half = (pts.max(0) + pts.min(0)) / 2, max(np.ptp(pts, axis=0).max() / 2, 1.0)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(0.0, centre[2] - half), max(0.0, centre[2] - half) + 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(title)
    ax.legend()
    paths.append(out / "trajectory_3d.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    def per_axis(child, platform, unit, error, limit, limit_label, error_label, name):
        fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
        for i, axis in enumerate("xyz"):
            axes[i].plot(t, platform[:, i], label="platform", color="tab:orange")
            axes[i].plot(t, child[:, i], label="child", color="tab:blue")
            axes[i].set_ylabel(f"{unit.format(axis)}")
        axes[0].legend(loc="best")
        axes[3].plot(t, error, color="tab:red", label=error_label.split(" [")[0])
        axes[3].axhline(limit, color="k", ls=":", lw=0.8, label=limit_label)
        axes[3].legend(loc="upper right", fontsize=8)
        axes[3].set_ylabel(error_label)
        axes[3].set_yscale("log")
        # plain tick labels: the default's mathtext ("10^-1") needs fonts some matplotlib
        # builds lack, and each missing one printed a warning on every plot
        axes[3].yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axes[3].yaxis.set_minor_formatter(NullFormatter())
        axes[3].set_xlabel("t [s]")
        fig.suptitle(title)
        paths.append(out / name)
        fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)

    per_axis(c, pl, "{} [m]", np.hypot(*(c - pl)[:, :2].T), 1.0,
             "capture radius 1 m", "horizontal error [m]", "position.png")
    per_axis(cv, pv, "v{} [m/s]", np.linalg.norm(cv - pv, axis=1), 0.5,
             "touchdown speed limit 0.5 m/s", "relative speed [m/s]", "velocity.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(("FL", "FR", "RR", "RL")):
        ax.plot(t, rot[:, i], lw=0.8, label=name)
    ax.axhline(rotor_limit, color="k", ls="--", lw=1, label="limit")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("rotor speed [rad/s]")
    ax.set_title(title)
    ax.legend(ncol=5, loc="lower right")
    paths.append(out / "rotors.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return paths


def write_video(frames: list, path: Path, fps: int) -> Path:
    """MP4 through OpenCV (GIF through matplotlib if the MP4 codec is missing)."""
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if writer.isOpened():
        for f in frames:
            writer.write(cv2.cvtColor(np.asarray(f), cv2.COLOR_RGB2BGR))
        writer.release()
        if path.exists() and path.stat().st_size > 0:
            return path
    gif = path.with_suffix(".gif")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.animation as animation
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    im = plt.imshow(frames[0])
    plt.axis("off")
    ani = animation.FuncAnimation(fig, lambda i: im.set_data(frames[i]), frames=len(frames))
    ani.save(str(gif), writer=animation.PillowWriter(fps=fps))
    plt.close(fig)
    return gif


def plot_learning_curve(csv_path: Path, out: Path, title: str = "",
                        xlabel: str = "agent steps (4 control steps each by default)") -> Path:
    """Success rate and mean return of the periodic evaluations against training steps
    (``evaluations.csv`` of a training run) as a PNG; curriculum stage changes are marked."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{csv_path} has no evaluations")
    steps = np.array([float(r["timesteps"]) for r in rows])
    success = np.array([float(r["success_rate"]) for r in rows])
    ret = np.array([float(r["mean_reward"]) for r in rows])
    stage = np.array([int(r["stage"]) for r in rows])
    minutes = np.array([float(r["wall_time_s"]) for r in rows]) / 60.0
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(steps) == 1:  # one evaluation: a point, and a range around it to draw it in
        ax.set_xlim(steps[0] - 1.0 - 0.1 * abs(steps[0]), steps[0] + 1.0 + 0.1 * abs(steps[0]))
    ax.plot(steps, 100 * success, "o-", color="tab:blue", label="success rate")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate (%)", color="tab:blue")
    ax.set_ylim(-5, 105)
    ax2 = ax.twinx()
    ax2.plot(steps, ret, "s--", color="tab:gray", ms=3, label="mean return")
    ax2.set_ylabel("mean return", color="tab:gray")
    for k in range(1, len(stage)):
        if stage[k] != stage[k - 1]:
            ax.axvline(steps[k], color="tab:red", lw=0.8)
    if len(steps) > 1 and np.all(np.diff(steps) > 0) and np.all(np.diff(minutes) > 0):
        top = ax.secondary_xaxis("top", functions=(lambda s: np.interp(s, steps, minutes),
                                                   lambda m: np.interp(m, minutes, steps)))
        top.set_xlabel("wall time (min)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
