"""The forgiving CSV reader: quaternion order, BOM, millimetres, directories, gaps, speed."""

import warnings

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax import DemonstrationError
from cinfer_jax.data import io
from cinfer_jax.inference import segmentation
from cinfer_jax.data.demonstration import RecordingWarning, find_gaps
from conftest import demo_and_truth


def _table(n=240, rate=120.0, angle=0.2):
    """A near-identity orientation (w ~ 1), as motion capture usually reports."""
    t = np.arange(n) / rate
    a = angle * np.sin(t)
    quat = np.column_stack([np.cos(a / 2), np.sin(a / 2) * 0.6, np.sin(a / 2) * 0.8, np.zeros(n)])
    pos = np.column_stack([0.1 * t, np.zeros(n), np.full(n, 0.5)])
    wrench = np.tile([0.0, 0.0, 2.0, 0.0, 0.0, 0.0], (n, 1))
    return t, pos, quat, wrench


def _write(path, header, columns, bom=False):
    text = ",".join(header) + "\n" + "\n".join(",".join(f"{x:.10g}" for x in row) for row in np.column_stack(columns))
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode() + b"\n")
    return path


WXYZ = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "fx", "fy", "fz", "mx", "my", "mz"]


def test_scalar_last_looking_values_under_scalar_first_names_warn_and_read_by_name(tmp_path):
    # qw near 0 and qz near +-1 is also a legal scalar-first half turn about z (the outside
    # validation set has such recordings), so the values alone only warn.
    t, pos, quat, wrench = _table()
    xyzw = quat[:, [1, 2, 3, 0]]
    path = _write(tmp_path / "xyzw.csv", WXYZ, [t, pos, xyzw, wrench])
    with pytest.warns(RecordingWarning) as record:
        demo = cj.load_csv(path)
    msg = str(record[0].message)
    assert "may be scalar-last" in msg and "--quat-order xyzw" in msg and "\n" not in msg
    norm = xyzw / np.linalg.norm(xyzw, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.sum(demo.quat * norm, axis=1)), 1.0, atol=1e-9)  # read by name
    demo = cj.load_csv(path, quat_order="xyzw")  # the four q columns in file order are x, y, z, w
    np.testing.assert_allclose(demo.quat, quat, atol=1e-9)


def test_scalar_last_header_needs_the_option(tmp_path):
    t, pos, quat, wrench = _table()
    header = ["t", "px", "py", "pz", "qx", "qy", "qz", "qw", "fx", "fy", "fz", "mx", "my", "mz"]
    path = _write(tmp_path / "named.csv", header, [t, pos, quat[:, [1, 2, 3, 0]], wrench])
    with pytest.raises(DemonstrationError, match=r"scalar-last order \(qx,qy,qz,qw\); pass --quat-order xyzw"):
        cj.load_csv(path)
    for order in ("xyzw", "wxyz"):  # positional x,y,z,w, or by name: the same here
        np.testing.assert_allclose(cj.load_csv(path, quat_order=order).quat, quat, atol=1e-9)


def test_explicit_wxyz_accepts_a_genuine_w_near_zero(tmp_path):
    t, pos, quat, wrench = _table()
    turned = quat[:, [1, 2, 3, 0]]  # as a scalar-first quaternion: a real orientation with w ~ 0
    path = _write(tmp_path / "turned.csv", WXYZ, [t, pos, turned, wrench])
    np.testing.assert_allclose(np.abs(cj.load_csv(path, quat_order="wxyz").quat), np.abs(turned), atol=1e-9)


def test_bom_millimetres_and_directory(tmp_path):
    t, pos, quat, wrench = _table()
    path = _write(tmp_path / "bom.csv", WXYZ, [t, pos * 1000.0, quat, wrench], bom=True)
    demo = cj.load_csv(path, units="mm")
    np.testing.assert_allclose(demo.position, pos, atol=1e-9)
    with pytest.raises(DemonstrationError, match="is a directory"):
        cj.load_csv(tmp_path)
    with pytest.raises(DemonstrationError, match="units must be one of m, mm"):
        cj.load_csv(path, units="inch")


def test_time_gap_is_warned_split_and_never_segmented_across(tmp_path):
    t, pos, quat, wrench = _table(n=480)
    t = t + np.where(np.arange(len(t)) >= 240, 1000.0, 0.0)  # a 1000 s gap in the middle
    path = _write(tmp_path / "gap.csv", WXYZ, [t, pos, quat, wrench])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        demo = cj.load_csv(path)
    assert any(issubclass(w.category, RecordingWarning) and "gap of 1e+03 s" in str(w.message) for w in caught)
    assert list(find_gaps(demo.time)) == [240]
    # velocities estimated per piece: the gap does not leak into them
    assert np.abs(demo.velocity[:, 0] - 0.1).max() < 1e-3
    runs, _ = segmentation.force_segments(demo, threshold=1.0)
    assert runs == [(0, 240), (240, 480)]


def test_bad_cells_still_name_line_and_column(tmp_path):
    t, pos, quat, wrench = _table(n=20)
    path = _write(tmp_path / "bad.csv", WXYZ, [t, pos, quat, wrench])
    lines = path.read_text().splitlines()
    fields = lines[5].split(",")
    fields[10] = "abc"
    lines[5] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DemonstrationError, match="line 6, column fz: not a number"):
        cj.load_csv(path)
    lines[5] = ",".join(lines[5].split(",")[:-1])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DemonstrationError, match="line 6 has 13 fields, expected 14"):
        cj.load_csv(path)


def test_two_file_csv_errors(tmp_path):
    t, pos, quat, wrench = _table()
    pose = _write(tmp_path / "pose.csv", WXYZ[:8], [t, pos, quat])
    wr = _write(tmp_path / "wrench.csv", ["t"] + WXYZ[8:], [t + 100.0, wrench])
    with pytest.raises(DemonstrationError, match="overlap in 0 samples"):
        cj.load_csv(pose, wrench_csv=wr)
    assert len(cj.load_csv(pose, wrench_csv=wr, time_offset=-100.0)) == len(t)
    with pytest.raises(DemonstrationError, match="expected a wrench CSV with columns t,fx"):
        cj.load_csv(pose, wrench_csv=pose)
    with pytest.raises(DemonstrationError, match="need a separate wrench file"):
        cj.load_csv(pose, time_offset=0.1)


def test_large_file_loads(tmp_path):
    """2 x 10^5 rows load whole (how fast is benchmarks' business: a wall clock in a test
    fails on a busy machine and passes a slow reader on a fast one)."""
    demo, _ = demo_and_truth("planar_relaxed")
    reps = 170
    n = len(demo) * reps
    table = np.column_stack([np.arange(n) / 120.0, np.tile(demo.position, (reps, 1)), np.tile(demo.quat, (reps, 1)),
                             np.tile(demo.force, (reps, 1)), np.tile(demo.moment, (reps, 1))])
    path = tmp_path / "big.csv"
    with path.open("w") as fh:
        fh.write(",".join(io.COLUMNS) + "\n")
        np.savetxt(fh, table, delimiter=",", fmt="%.12g")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        big = cj.load_csv(path)
    assert len(big) == n
    np.testing.assert_allclose(big.position[-1], demo.position[-1], atol=1e-9)  # the last row read, not truncated
    np.testing.assert_allclose(big.force[n // 2], demo.force[(n // 2) % len(demo)], atol=1e-9)


def test_load_is_the_one_reader_of_the_api_and_the_cli(tmp_path):
    """cj.load: CSV or bag by the file, compensation and given noise applied and
    reported, options that do not apply named (the CLI prints them as flags)."""
    from cinfer_jax.data import LoadOptionError, SensorSetup

    demo, _ = demo_and_truth("planar", seed=5, duration=2.0)
    path = cj.save_csv(demo, tmp_path / "p.csv")
    loaded, info = cj.load(path, noise={"force": 0.1})
    assert (info["format"], info["samples"], info["noise_given"]) == ("csv", len(demo), {"force": 0.1})
    np.testing.assert_allclose(loaded.position, demo.position, atol=1e-9)
    # a tool of 0.3 kg hanging at the sensor: its weight is taken off the force
    heavy, info = cj.load(path, sensor=SensorSetup(tool_mass=0.3))
    assert "compensation" in info
    assert np.abs(np.asarray(heavy.force) - np.asarray(loaded.force)).max() > 1.0  # ~2.9 N of weight removed
    with pytest.raises(LoadOptionError) as bad:
        cj.load(path, pose_topic="/pose", child_frame="tool")
    assert bad.value.options == ("pose_topic", "child_frame") and "only for bag" in str(bad.value)
    with pytest.raises(LoadOptionError, match="need two clocks"):
        cj.load(path, time_offset=0.1)
    with pytest.raises(FileNotFoundError):
        cj.load(tmp_path / "missing.csv")
