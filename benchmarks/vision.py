"""Camera and detector cost: milliseconds per frame for rendering and for detection.

    python benchmarks/vision.py [--frames 60] [--resolution 256]

Renders frames of the downward camera from child poses over the platform (heights 0.6-4 m,
small tilts), with the planar renderer and with PyBullet's TinyRenderer, and times the
AprilTag detection on them: over the whole frame (``camera_roi=False``) and as the camera
searches with ``camera_roi`` (the platform's outline, half size for a tag over 64 px, one
pose). Prints medians and 95th percentiles. The real-time factor of the
environment with the camera on comes from ``benchmarks/env_throughput.py --observation vision``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from aerial_recovery_env import AerialRecoveryEnv
from aerial_recovery_env.rotations import euler_to_rot
from aerial_recovery_env.sensors.camera import DECIMATE_SIDE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--resolution", type=int, default=256)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    poses = [(rng.uniform(0.6, 4.0), rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.3, 0.3, 3))
             for _ in range(args.frames)]
    print(f"{'renderer':10s} {'px':>5s} {'render ms (median / p95)':>26s} "
          f"{'detect ms (median / p95)':>26s} {'window ms (median / p95)':>26s} "
          f"{'tags/frame':>10s}")
    for renderer in ("planar", "tiny"):
        env = AerialRecoveryEnv(scenario="circling", camera_renderer=renderer,
                                camera_resolution=args.resolution)
        env.reset(seed=0)
        ms = env.truth().mother
        t_r, t_d, t_w, found = [], [], [], []
        cam = env.sensors["camera"]
        for h, off, e in poses:
            p = ms.platform_position + ms.rotation @ np.array([off[0], off[1], h])
            env.set_child_state(p, ms.velocity, ms.rotation @ euler_to_rot(*e))
            t0 = time.perf_counter()
            img = env.sensors["camera"].render_camera()
            t1 = time.perf_counter()
            dets = cam.detector.detect(img)
            t2 = time.perf_counter()
            win = cam.platform_window()
            big = dets and max(d.pixel_area for d in dets) ** 0.5 > DECIMATE_SIDE
            if win is not None:
                cam.detector.detect(img, win, 2.0 if big else 1.0, best_only=True)
            t3 = time.perf_counter()
            t_r.append(1e3 * (t1 - t0))
            t_d.append(1e3 * (t2 - t1))
            t_w.append(1e3 * (t3 - t2))
            found.append(len(dets))
        env.close()
        r50, r95 = np.median(t_r), np.percentile(t_r, 95)
        d50, d95 = np.median(t_d), np.percentile(t_d, 95)
        w50, w95 = np.median(t_w), np.percentile(t_w, 95)
        print(f"{renderer:10s} {args.resolution:5d} {r50:12.2f} / {r95:6.2f}      "
              f"{d50:12.2f} / {d95:6.2f}      {w50:12.2f} / {w95:6.2f}      "
              f"{np.mean(found):6.2f}")


if __name__ == "__main__":
    main()
