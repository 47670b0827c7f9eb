"""Recordings: CSV round trip, slicing, frames, velocity estimation, and bad input."""

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax import DemonstrationError
from cinfer_jax.data import io
from cinfer_jax.data.velocity import continuous_quaternions, estimate_velocities
from conftest import demo_and_truth


def _write(tmp_path, header, rows):
    p = tmp_path / "demo.csv"
    p.write_text(",".join(header) + "\n" + "\n".join(",".join(str(x) for x in r) for r in rows) + "\n")
    return p


def _rows(n=20):
    t = np.arange(n) / 120.0
    return [[t[i], 0.01 * i, 0, 0.5, 1, 0, 0, 0, 0, 0, 2.0, 0, 0, 0] for i in range(n)]


def test_round_trip_and_slicing(tmp_path):
    demo, _ = demo_and_truth("planar_relaxed")
    path = cj.save_csv(demo, tmp_path / "d.csv")
    back = cj.load_csv(path)
    assert len(back) == len(demo) == 1200
    np.testing.assert_allclose(back.position, demo.position, atol=1e-9)
    np.testing.assert_allclose(back.force, demo.force, atol=1e-8)
    np.testing.assert_allclose(back.velocity, demo.velocity, atol=1e-6)
    part = back[100:250]
    assert len(part) == 150 and part.time[0] == back.time[100]
    np.testing.assert_array_equal(part.velocity, back.velocity[100:250])  # not re-estimated


def test_body_frame_wrench_is_rotated_to_world(tmp_path):
    demo, _ = demo_and_truth("point_on_plane")
    path = cj.save_csv(demo, tmp_path / "b.csv", wrench_frame="body")
    world = cj.load_csv(tmp_path / "b.csv", wrench_frame="body")
    np.testing.assert_allclose(world.force, demo.force, atol=1e-7)
    np.testing.assert_allclose(world.moment, demo.moment, atol=1e-7)
    raw = cj.load_csv(path)  # read as if world: differs
    assert np.abs(raw.force - demo.force).max() > 0.1


def test_columns_in_any_order(tmp_path):
    header = list(io.COLUMNS)
    rows = _rows()
    perm = [13 - i for i in range(14)]
    p = _write(tmp_path, [header[i] for i in perm], [[r[i] for i in perm] for r in rows])
    demo = cj.load_csv(p)
    np.testing.assert_allclose(demo.force[:, 2], 2.0)


@pytest.mark.parametrize("case, message", [
    ("missing_file", "no such file"),
    ("missing_column", "missing columns mz"),
    ("extra_column", "unexpected columns extra"),
    ("text", "not a number"),
    ("nan", "non-finite"),
    ("inf", "non-finite"),
    ("zero_quat", "quaternion is zero"),
    ("non_unit_quat", "norm 1.1"),
    ("time_backwards", "not strictly increasing"),
    ("too_few", "too few samples"),
    ("short_row", "fields"),
])
def test_bad_input_is_a_clear_error(tmp_path, case, message):
    header, rows = list(io.COLUMNS), _rows()
    if case == "missing_file":
        path = tmp_path / "nope.csv"
    else:
        if case == "missing_column":
            header, rows = header[:-1], [r[:-1] for r in rows]
        elif case == "extra_column":
            header, rows = header + ["extra"], [r + [0] for r in rows]
        elif case == "text":
            rows[3][2] = "abc"
        elif case == "nan":
            rows[4][9] = "nan"
        elif case == "inf":
            rows[4][1] = "inf"
        elif case == "zero_quat":
            rows[5][4:8] = [0, 0, 0, 0]
        elif case == "non_unit_quat":
            rows[5][4] = 1.1
        elif case == "time_backwards":
            rows[6][0] = rows[4][0]
        elif case == "too_few":
            rows = rows[:2]
        elif case == "short_row":
            rows[2] = rows[2][:5]
        path = _write(tmp_path, header, rows)
    with pytest.raises(DemonstrationError, match=message) as info:
        cj.load_csv(path)
    assert "\n" not in str(info.value)


def test_slightly_non_unit_quaternions_are_normalised(tmp_path):
    rows = _rows()
    rows[3][4] = 1.0005
    demo = cj.load_csv(_write(tmp_path, list(io.COLUMNS), rows))
    np.testing.assert_allclose(np.linalg.norm(demo.quat, axis=1), 1.0, atol=1e-12)


def test_quaternion_sign_flips_are_harmless():
    t = np.arange(240) / 120.0
    angle = 0.5 * np.sin(2 * np.pi * 0.5 * t)
    quat = np.column_stack([np.cos(angle / 2), np.zeros_like(t), np.zeros_like(t), np.sin(angle / 2)])
    flipped = quat * np.where(np.arange(len(t)) % 7 == 3, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(np.abs(continuous_quaternions(flipped)), np.abs(quat))
    _, omega = estimate_velocities(t, np.zeros((len(t), 3)), flipped)
    expected = 0.5 * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)
    np.testing.assert_allclose(omega[20:-20, 2], expected[20:-20], rtol=0.02, atol=5e-3)
    np.testing.assert_allclose(omega[:, :2], 0.0, atol=1e-12)


def test_velocity_estimate_on_noisy_motion():
    """0.3 mm noise at 120 Hz: raw differences are ~50 mm/s off; ours about 1 mm/s."""
    rng = np.random.default_rng(0)
    t = np.arange(1200) / 120.0
    pos = np.column_stack([0.1 * np.sin(2 * np.pi * 0.3 * t), 0.05 * np.cos(2 * np.pi * 0.2 * t), 0 * t])
    vel = np.column_stack([0.1 * 2 * np.pi * 0.3 * np.cos(2 * np.pi * 0.3 * t), -0.05 * 2 * np.pi * 0.2 * np.sin(2 * np.pi * 0.2 * t), 0 * t])
    quat = np.tile([1.0, 0, 0, 0], (len(t), 1))
    v, _ = estimate_velocities(t, pos + rng.normal(scale=3e-4, size=pos.shape), quat)
    rms = np.sqrt(np.mean((v - vel) ** 2))
    assert rms < 2e-3, rms


def test_demonstration_from_arrays_validates_shapes():
    with pytest.raises(DemonstrationError, match="position"):
        cj.Demonstration.from_arrays(np.arange(5.0), np.zeros((5, 2)), np.tile([1.0, 0, 0, 0], (5, 1)), np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(DemonstrationError, match="wrench_frame"):
        cj.Demonstration.from_arrays(np.arange(5.0), np.zeros((5, 3)), np.tile([1.0, 0, 0, 0], (5, 1)), np.zeros((5, 3)), np.zeros((5, 3)), wrench_frame="sensor")
