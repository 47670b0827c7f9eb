"""ROS 1 bags, ROS 2 MCAP bags, bare MCAP files and two-file CSVs of one synthetic
demonstration on two clocks (pose 120 Hz, wrench 1 kHz in the sensor frame, different
start times, a quaternion sign flip, a gap) give the same fit as the one-clock CSV.

The files are written by rosbags' own writers and read back by rosbags' readers; nothing
is mocked.  One demonstration per module, fitted with modest settings."""

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.data import bags
from cinfer_jax.data import io
from cinfer_jax.data import noise
from cinfer_jax.data import streams
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.data.demonstration import RecordingWarning, find_gaps
from cinfer_jax.inference.evaluation import summarize_errors
from cinfer_jax.core.geometry import rotation_matrix

FIT = dict(restarts=4, irls_iterations=5)
GAP = (3.0, 3.5)  # seconds without pose or wrench samples
FLIP = slice(200, 260)  # pose samples stored as -q


def _cinfer() -> list[str]:
    exe = Path(sys.executable).with_name("cinfer")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "cinfer_jax.cli"]


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bags")
    demo, truth = synthetic.generate("planar", seed=0, config=synthetic.SyntheticConfig(duration=6.0))
    one_clock = cj.save_csv(demo, tmp / "one_clock.csv")
    # wrench: 1 kHz, sensor axes, starting 13.7 ms before the first pose
    tw, fw, mw = streams.upsample_wrench(demo, 1000.0, "body", start_offset=-0.0137)
    tw = np.append(tw, demo.time[-1] + 1e-3)
    fw, mw = np.vstack([fw, fw[-1]]), np.vstack([mw, mw[-1]])
    quat = demo.quat.copy()
    quat[FLIP] *= -1.0
    keep_p = (demo.time < GAP[0]) | (demo.time >= GAP[1])
    keep_w = (tw < GAP[0]) | (tw >= GAP[1])
    pose = (demo.time[keep_p], demo.position[keep_p], quat[keep_p])
    wrench = (tw[keep_w], fw[keep_w], mw[keep_w])
    paths = {"ros1": bags.write_bag(tmp / "demo.bag", pose, wrench, format="ros1", pose_type="tf"),
             "mcap": bags.write_bag(tmp / "demo_mcap", pose, wrench, format="ros2-mcap")}
    paths["bare"] = Path(shutil.copy(next(paths["mcap"].glob("*.mcap")), tmp / "bare.mcap"))
    paths["pose_csv"], paths["wrench_csv"] = io.save_streams_csv(tmp / "pose.csv", tmp / "wrench.csv", pose, wrench)
    reference = cj.fit(cj.load_csv(one_clock), "planar", **FIT)
    assert summarize_errors(truth.geometry, reference.geometry)["angle_deg"] < 1.0
    return {"demo": demo, "truth": truth, "paths": paths, "reference": reference, "tmp": tmp, "pose": pose}


def _assert_same_fit(rec, fitted):
    errs = summarize_errors(rec["reference"].geometry, fitted)
    assert errs["angle_deg"] < 1.0 and errs["distance_m"] < 2e-3, errs
    truth = summarize_errors(rec["truth"].geometry, fitted)
    assert truth["angle_deg"] < 1.0 and truth["distance_m"] < 2e-3, truth


def test_writer_fields_read_back_raw(rec):
    """Independent of our reader: rosbags' AnyReader sees w, x, y, z where we wrote them."""
    from rosbags.highlevel import AnyReader

    with AnyReader([rec["paths"]["ros1"]]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/pose")
        _, stamp, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
    tr = msg.transforms[0]
    q = rec["pose"][2][0]
    assert (tr.transform.rotation.w, tr.transform.rotation.x, tr.transform.rotation.z) == (q[0], q[1], q[3])
    assert tr.header.frame_id == "world" and tr.child_frame_id == "tool" and stamp == 1_700_000_000 * 10**9


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_bag_fits_like_the_one_clock_csv(rec, kind):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        demo, info = cj.load_bag(rec["paths"][kind], return_report=True)
    messages = [str(w.message) for w in caught if issubclass(w.category, RecordingWarning)]
    assert any("gap of" in m for m in messages), messages
    assert info["pose_topic"] == "/pose" and info["wrench_topic"] == "/wrench"
    assert info["filter_samples"] > 1 and abs(info["wrench_rate_hz"] - 1000) < 1 and abs(info["pose_rate_hz"] - 120) < 1
    assert len(info["gaps"]) == 1 and info["gaps"][0][0] < GAP[0] <= GAP[1] <= info["gaps"][0][1]
    assert len(find_gaps(demo.time)) == 1
    # sign flip undone: consecutive quaternions agree; times are seconds from the first pose stamp
    assert (np.einsum("ij,ij->i", demo.quat[1:], demo.quat[:-1]) > 0.0).all() and demo.time[0] == 0.0
    _assert_same_fit(rec, cj.fit(demo, "planar", **FIT).geometry)


def test_bare_mcap_and_bag_directory_read_the_same(rec):
    a = cj.load_bag(rec["paths"]["mcap"])
    b = cj.load_bag(rec["paths"]["bare"])
    c = cj.load_bag(next(rec["paths"]["mcap"].glob("*.mcap")))  # the storage file inside the bag
    for other in (b, c):
        np.testing.assert_array_equal(a.time, other.time)
        np.testing.assert_allclose(a.force, other.force, atol=1e-12)


def test_two_file_csv_fits_like_the_one_clock_csv(rec):
    demo = cj.load_csv(rec["paths"]["pose_csv"], wrench_csv=rec["paths"]["wrench_csv"], wrench_frame="body")
    assert len(find_gaps(demo.time)) == 1
    _assert_same_fit(rec, cj.fit(demo, "planar", **FIT).geometry)


def test_time_offset_shifts_the_wrench_clock(rec):
    base = cj.load_bag(rec["paths"]["mcap"])
    shifted = cj.load_bag(rec["paths"]["mcap"], time_offset=0.05)  # wrench stamps 50 ms later
    i = len(base) // 3
    j = np.searchsorted(shifted.time, base.time[i] + 0.05)
    np.testing.assert_allclose(shifted.time[j], base.time[i] + 0.05, atol=1e-9)
    # what was at t is now at t + 0.05 (in body axes, rotated with the pose of its own instant)
    fb = np.einsum("ji,j->i", rotation_matrix(base.quat[i]), base.force[i])
    fs = np.einsum("ji,j->i", rotation_matrix(shifted.quat[j]), shifted.force[j])
    assert np.linalg.norm(fs - fb) < 0.05 * max(1.0, np.linalg.norm(fb))


def test_uniform_rate_option_resamples_poses_by_slerp(rec):
    demo = cj.load_bag(rec["paths"]["ros1"], rate=100.0)
    dt = np.diff(demo.time)
    assert np.allclose(dt[dt < 0.1], 0.01) and len(find_gaps(demo.time)) == 1
    np.testing.assert_allclose(np.linalg.norm(demo.quat, axis=1), 1.0, atol=1e-12)


def test_cli_topics_and_fit_from_the_installed_command(rec, tmp_path):
    top = subprocess.run([*_cinfer(), "topics", str(rec["paths"]["ros1"])], capture_output=True, text=True, timeout=120)
    assert top.returncode == 0, top.stderr
    rows = {r["topic"]: r for r in json.loads(top.stdout)}
    assert rows["/pose"]["type"] == "tf2_msgs/msg/TFMessage" and rows["/pose"]["frames"] == {"world -> tool": len(rec["pose"][0])}
    assert rows["/wrench"]["role"] == "wrench" and abs(rows["/wrench"]["rate_hz"] - 1000) < 1
    fit = subprocess.run([*_cinfer(), "fit", str(rec["paths"]["mcap"]), "--model", "planar", "--restarts", "4",
                          "--irls-iterations", "5"], capture_output=True, text=True, timeout=300)
    assert fit.returncode == 0, fit.stderr
    out = json.loads(fit.stdout)
    assert out["recording"]["format"] == "bag" and len(out["recording"]["gaps"]) == 1
    assert "gap of" in fit.stderr and "Traceback" not in fit.stderr
    _assert_same_fit(rec, {k: np.asarray(v) for k, v in out["geometry"].items()})


# --- choosing topics and frames; bad input ---------------------------------------------------

@pytest.fixture(scope="module")
def crowded(tmp_path_factory):
    """Two pose topics, a tf topic with two transforms, no wrench: written with rosbags directly."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    path = tmp_path_factory.mktemp("crowded") / "crowded.bag"
    tf_type = "geometry_msgs/msg/TransformStamped"
    with Writer(path) as writer:
        c1 = writer.add_connection("/mocap/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        c2 = writer.add_connection("/robot/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        c3 = writer.add_connection("/tf_pairs", tf_type, typestore=store)
        for i in range(5):
            ns = 10**9 + i * 10**7
            hdr = T["std_msgs/msg/Header"](seq=i, stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=i * 10**7),
                                            frame_id="world")
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=float(i)),
                                               orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            msg = T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=pose)
            writer.write(c1, ns, store.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped"))
            writer.write(c2, ns, store.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped"))
            for child in ("tool", "camera"):
                tr = T[tf_type](header=hdr, child_frame_id=child, transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
                writer.write(c3, ns, store.serialize_ros1(tr, tf_type))
    return path


@pytest.mark.parametrize("kwargs, message", [
    ({}, "3 pose topics, choose one with --pose-topic"),
    # (no wrench topic at all is a pose-only recording: test_bag_without_a_wrench_topic...)
    ({"pose_topic": "/mocap/pose", "wrench_topic": "/ft"}, "no topic '/ft'; wrench topics: none"),
    ({"pose_topic": "/nope"}, "no topic '/nope'; pose topics: /mocap/pose (PoseStamped, 5 msgs)"),
    ({"pose_topic": "/tf_pairs"}, "has 2 transforms, choose with --parent-frame/--child-frame"),
    ({"pose_topic": "/tf_pairs", "child_frame": "arm"}, "no transform * -> arm; it has: world -> tool, world -> camera"),
])
def test_topic_choice_errors_are_one_line(crowded, kwargs, message):
    with pytest.raises(cj.DemonstrationError) as info:
        cj.load_bag(crowded, **kwargs)
    text = str(info.value)
    assert message in text and "\n" not in text


def test_cli_bag_errors_one_line_exit_2(crowded, tmp_path, capsys):
    from cinfer_jax import cli

    not_a_bag = tmp_path / "x.bag"
    not_a_bag.write_text("hello")
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    for argv, message in [(["fit", str(crowded), "--model", "planar"], "choose one with --pose-topic"),
                          (["fit", str(not_a_bag), "--model", "planar"], "cannot read as a ROS bag"),
                          (["topics", str(empty_dir)], "not a ROS bag"),
                          (["fit", str(crowded), "--model", "planar", "--quat-order", "xyzw"], "only for CSV input")]:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap"])
def test_bag_without_a_wrench_topic_is_a_pose_only_recording(rec, fmt):
    """Camera tracking alone (no force/torque sensor): the poses with an all-zero wrench."""
    path = bags.write_bag(rec["tmp"] / f"poses_only_{fmt}", rec["pose"], None, format=fmt)
    assert [r["role"] for r in bags.list_topics(path)] == ["pose"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)  # the gap
        demo, info = bags.load_bag(path, return_report=True)
    assert info["wrench_topic"] is None and info["wrench_rate_hz"] is None
    assert not noise.has_wrench(demo) and noise.estimate_noise(demo).wrench_source == "no wrench (pose only)"
    keep = (rec["demo"].time < GAP[0]) | (rec["demo"].time >= GAP[1])
    np.testing.assert_allclose(demo.position, rec["demo"].position[keep], atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(demo.quat * rec["demo"].quat[keep], axis=1)), 1.0, atol=1e-9)
