"""The plots a user reads: labelled thresholds, equal 3D scales, a learning curve of one
evaluation without warnings."""

from __future__ import annotations

import warnings

import numpy as np

from train.evaluate import Trace
from train.plots import plot_episode, plot_learning_curve


def test_one_evaluation_learning_curve_draws_without_warnings(tmp_path):
    csv = tmp_path / "evaluations.csv"
    csv.write_text("timesteps,wall_time_s,stage,success_rate,mean_reward\n"
                   "1000,12.0,0,0.5,3.0\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = plot_learning_curve(csv, tmp_path / "curve.png", "one point")
    assert out.stat().st_size > 1000


def test_episode_plots_label_thresholds_and_scale_3d_equally(tmp_path, monkeypatch):
    import matplotlib.figure

    saved = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, path, **kw: saved.append((self, path)))
    tr = Trace()
    for k in range(50):  # a child climbing beside a platform on a wide circle
        a = 0.02 * k
        tr.t.append(0.1 * k)
        tr.platform.append([40 * np.cos(a), 40 * np.sin(a), 8.0])
        tr.child.append([40 * np.cos(a) - 5, 40 * np.sin(a), 0.2 * k])
        tr.reference.append([40 * np.cos(a) - 4, 40 * np.sin(a), 0.2 * k])
        tr.child_v.append([0.0, 0.8, 0.2])
        tr.platform_v.append([0.0, 0.8, 0.0])
        tr.rotors.append([400.0] * 4)
    plot_episode(tr, tmp_path, "test", 1100.0)
    figs = {str(p).rsplit("/", 1)[-1]: f for f, p in saved}
    ax3d = figs["trajectory_3d.png"].axes[0]
    spans = [np.ptp(lim) for lim in (ax3d.get_xlim(), ax3d.get_ylim(), ax3d.get_zlim())]
    np.testing.assert_allclose(spans, spans[0])
    labels = [line.get_label() for line in ax3d.get_lines()]
    assert labels.index("MPC reference") > labels.index("child")  # drawn on top
    for name, want in (("position.png", "capture radius 1 m"),
                       ("velocity.png", "touchdown speed limit 0.5 m/s")):
        err_ax = figs[name].axes[3]
        assert want in [t.get_text() for t in err_ax.get_legend().get_texts()]


def test_episode_plots_draw_without_font_warnings(tmp_path, caplog):
    """The error panel's log axis has plain tick labels: matplotlib's mathtext default needs
    fonts that some builds lack, and it printed a warning per missing font on every plot."""
    import logging

    tr = Trace()
    for k in range(30):
        tr.t.append(0.1 * k)
        tr.platform.append([10.0, 0.0, 8.0])
        tr.child.append([10.0 - 3.0 * np.exp(-0.2 * k), 0.0, 8.5])
        tr.reference.append([10.0, 0.0, 8.5])
        tr.child_v.append([0.1, 0.0, 0.0])
        tr.platform_v.append([0.0, 0.0, 0.0])
        tr.rotors.append([400.0] * 4)
    with caplog.at_level(logging.WARNING, logger="matplotlib"):
        paths = plot_episode(tr, tmp_path, "fonts", 1100.0)
    assert all(p.stat().st_size > 1000 for p in paths)
    assert not [r for r in caplog.records if r.name.startswith("matplotlib")]
