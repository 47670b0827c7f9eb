"""Figures of recordings with gaps: the time axis collapses a gap instead of squeezing
the data, and the gap is marked with its length."""

import matplotlib.image
import numpy as np

from cinfer_jax import plotting
from cinfer_jax.inference.segmentation import Inference
from conftest import demo_and_truth


def test_a_long_gap_is_collapsed_on_the_time_axis(tmp_path):
    demo, _ = demo_and_truth("planar_relaxed", seed=1, duration=2.0)
    time = demo.time.copy()
    time[120:] += 1000.0  # a 1000 s pause after the first second
    shown, gaps = plotting.display_time(time)
    assert len(gaps) == 1 and abs(gaps[0][1] - (1000.0 + np.median(np.diff(demo.time)))) < 1e-6
    assert shown[-1] - shown[0] < demo.duration + 0.1  # the data keep the width of the figure
    assert np.all(np.diff(shown) > 0)
    np.testing.assert_allclose(np.diff(shown[:120]), np.diff(time[:120]))
    gapped = type(demo)(**{**demo.__dict__, "time": time})
    path = plotting.plot_inference(gapped, Inference([], [], 0.2), tmp_path / "gap.png")
    image = matplotlib.image.imread(path)  # a PNG that opens, of a figure's size, with something drawn
    assert image.ndim == 3 and image.shape[0] >= 200 and image.shape[1] >= 300, image.shape
    rgb = image[..., :3]
    assert np.mean(np.any(np.abs(rgb - rgb[0, 0]) > 0.1, axis=-1)) > 0.01  # over 1 % of pixels not background


def test_no_gap_leaves_time_unchanged():
    demo, _ = demo_and_truth("planar_relaxed", seed=1, duration=2.0)
    shown, gaps = plotting.display_time(demo.time)
    assert gaps == [] and np.array_equal(shown, demo.time)
