"""No silent wrong answers: ``select`` and ``infer`` say when no candidate explains a
recording (exit status 3, ``model: null``, the likely causes), name the reading of the
file that does explain it (the wrench in the other axes, the other quaternion order), and
use it under ``--wrench-frame auto`` / ``--quat-order auto``.

Every recording is written by the test: a pen on a tilted plane (the project's generator,
seeds 61-62, not used in developing the selector) and a point on a sphere (written here,
a constraint outside the candidates).  Each case runs the installed ``cinfer``.
"""

import json
import subprocess

import numpy as np
import pytest

from cinfer_jax import save_csv
from cinfer_jax.inference import evaluation
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.inference.selection import UNEXPLAINED_CAUSES

DURATION = 3.0


def _cinfer(*argv, timeout=900):
    res = subprocess.run(["cinfer", *map(str, argv)], capture_output=True, text=True, timeout=timeout)
    assert "Traceback" not in res.stderr, res.stderr
    return res.returncode, (json.loads(res.stdout) if res.stdout.strip() else None), res.stderr


def _pen(seed):
    return synthetic.generate("point_on_plane", seed=seed, config=synthetic.SyntheticConfig(duration=DURATION))


def _rotation_deg(quat):
    return float(np.degrees(2 * np.arccos(np.clip(np.abs(quat[:, 0]), 0.0, 1.0))).mean())


def _write(path, time, position, quat_columns, force, moment):
    with path.open("w") as fh:
        fh.write("t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz\n")
        for row in zip(time, *position.T, *quat_columns.T, *force.T, *moment.T):
            fh.write(",".join(f"{x:.10g}" for x in row) + "\n")


def _sphere(seed, radius=0.12):
    """A stylus tip held on a ball (centre c, radius R): the tip ``c + R u(t)`` slides over
    it with the body turning freely, pushed along the inward normal with Coulomb friction
    against the tip's velocity; 0.3 mm / 0.3 deg / 0.05 N / 0.003 N m noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, DURATION, 1 / 120)
    centre, tip_body = np.array([0.4, -0.1, 0.3]), np.array([0.02, -0.03, 0.11])
    lat = 0.6 + 0.35 * np.sin(2 * np.pi * 0.4 * t)
    lon = 0.9 * np.sin(2 * np.pi * 0.23 * t + 0.3) + 0.5 * t
    u = np.column_stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    tip = centre + radius * u
    angles = np.column_stack([0.4 * np.sin(2 * np.pi * f * t + p) for f, p in ((0.3, 0.1), (0.21, 1.0), (0.17, 2.0))])
    base = np.array([0.9, 0.1, -0.3, 0.3])
    quat = []
    for a in angles:  # a free orientation: base turned by a small rotation vector
        angle = np.linalg.norm(a)
        dq = np.r_[np.cos(angle / 2), np.sin(angle / 2) * a / max(angle, 1e-12)]
        w1, v1, w2, v2 = base[0], base[1:], dq[0], dq[1:]
        q = np.r_[w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)]
        quat.append(q / np.linalg.norm(q))
    quat = np.array(quat)
    rot = np.stack([np.asarray(rotation_matrix(q)) for q in quat])
    lever = np.einsum("nij,j->ni", rot, tip_body)
    position = tip - lever
    velocity = np.gradient(tip, t, axis=0)
    speed = np.linalg.norm(velocity, axis=1, keepdims=True)
    push = 3.0 + 1.0 * np.sin(2 * np.pi * 0.5 * t)[:, None]
    force = -push * u - 0.25 * push * velocity / np.maximum(speed, 1e-9)  # on the tool: the reaction and friction
    moment = np.cross(lever, force)
    position = position + rng.normal(scale=3e-4, size=position.shape)
    noisy = []
    for q in quat:
        e = rng.normal(scale=np.radians(0.3), size=3)
        angle = np.linalg.norm(e)
        dq = np.r_[np.cos(angle / 2), np.sin(angle / 2) * e / max(angle, 1e-12)]
        w1, v1, w2, v2 = dq[0], dq[1:], q[0], q[1:]
        noisy.append(np.r_[w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)])
    force = force + rng.normal(scale=0.05, size=force.shape)
    moment = moment + rng.normal(scale=0.003, size=moment.shape)
    return t, position, np.array(noisy), force, moment


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("verdicts")
    body_demo, body_truth = _pen(61)
    save_csv(body_demo, root / "sensor_frame.csv", wrench_frame="body")  # an F/T sensor's axes, no flag given
    last_demo, last_truth = _pen(62)
    assert _rotation_deg(last_demo.quat) > 90  # far from identity: the order matters
    _write(root / "scalar_last.csv", last_demo.time, last_demo.position, last_demo.quat[:, [1, 2, 3, 0]],
           last_demo.force, last_demo.moment)
    _write(root / "sphere.csv", *_sphere(63))
    return root, {"sensor_frame": body_truth, "scalar_last": last_truth}


@pytest.mark.slow(expected_s=58)
def test_a_sensor_frame_wrench_read_as_world_is_no_confident_answer(recordings):
    root, truth = recordings
    rc, out, err = _cinfer("select", root / "sensor_frame.csv")
    assert rc == 3 and out["model"] is None, (rc, out and out["model"])
    verdict = out["verdict"]
    assert not verdict["explained"] and verdict["quality"]["poor_fraction"] > 0.5
    assert verdict["readings"]["explains"] == "--wrench-frame body"
    assert "no candidate explains this recording" in err and "--wrench-frame body" in err


@pytest.mark.slow(expected_s=61)
def test_scalar_last_quaternions_are_read_right_under_auto(recordings):
    root, truth = recordings
    rc, out, err = _cinfer("select", root / "scalar_last.csv", "--quat-order", "auto")
    assert rc == 0, err
    assert out["model"] == "point_on_plane" and out["verdict"]["explained"]
    assert out["recording"]["quat_order"] == "xyzw" and out["recording"]["auto"] == "--quat-order xyzw"
    geometry = {k: np.asarray(v) for k, v in out["fits"]["point_on_plane"]["geometry"].items()}
    err_geo = evaluation.geometry_errors(truth["scalar_last"].geometry, geometry, "point_on_plane")
    assert err_geo["normal"] < 1.0 and err_geo["offset"] < 2e-3, err_geo


@pytest.mark.slow(expected_s=23)
def test_a_constraint_outside_the_candidates_gets_no_candidate(recordings):
    root, _ = recordings
    rc, out, err = _cinfer("select", root / "sphere.csv")
    assert rc == 3 and out["model"] is None
    verdict = out["verdict"]
    assert not verdict["explained"] and verdict["likely_causes"] == list(UNEXPLAINED_CAUSES)
    assert verdict["readings"]["explains"] is None and len(verdict["readings"]["tried"]) == 3
    assert "likely causes" in err and "a constraint outside the candidates" in err
    rc, out, _ = _cinfer("select", root / "sphere.csv", "--best-anyway")
    assert rc == 0 and out["model"] == out["verdict"]["best"] and not out["verdict"]["explained"]


@pytest.mark.slow(expected_s=21)
def test_a_screw_turned_three_times_is_fitted_through_every_turn():
    """A lead screw turned three full turns (and back by one), written here from the
    screw's own helix with the project's wrench synthesis (seed 64, not used in
    developing the turn count): the helix angle must not wrap at +-pi (a pose gives the
    angle only modulo a turn; ``SampleBatch.turned`` gives the count)."""
    from cinfer_jax import fit
    from cinfer_jax.data.batch import accumulated_rotation
    from cinfer_jax.models import sampling as S
    from cinfer_jax.models._common import true_line

    rng = np.random.default_rng(64)
    t = np.arange(0.0, 8.0, 1 / 120)
    axis_dir, center = S.random_unit(rng), S.random_centre(rng)
    line, frame = true_line(axis_dir, center)
    axis, base = frame[:, 2], S.random_quat(rng)
    pitch, offset_world = 0.005, -0.06 * S.orthonormal_pair(axis)[0]
    ease = lambda x: 3 * np.clip(x, 0, 1) ** 2 - 2 * np.clip(x, 0, 1) ** 3  # noqa: E731
    angle = 6 * np.pi * ease(t / 6.0) - 2 * np.pi * ease((t - 6.0) / 2.0)  # three turns, then one back
    assert angle.max() > 5.5 * np.pi  # about three turns from the first sample
    quat = S.rotate_about(axis, angle, base)
    rot0 = S.rotation(base)
    offset = rot0.T @ offset_world
    position = S.body_origin(center + pitch * angle[:, None] * axis, quat, offset)
    params = {"axis_rotvec": line["line_rotvec"], "axis_offset": line["line_offset"], "pitch": pitch,
              "phase": center @ axis, "body_axis": rot0.T @ axis, "body_ref": rot0.T @ frame[:, 0],
              "body_offset": offset}
    cfg = synthetic.SyntheticConfig(duration=float(t[-1]))
    pos, q, force, moment, truth = synthetic.constrained_piece("screw", rng, t, cfg, motion=(position, quat, params))
    demo = synthetic.noisy_demonstration(rng, t, pos, q, force, moment, cfg.noise)
    turned = accumulated_rotation(demo.time, demo.angular_velocity) @ axis
    assert np.max(np.abs(turned - angle)) < 0.1  # the accumulated rotation follows the turns
    result = fit(demo, "screw")
    err = evaluation.geometry_errors(truth.geometry, result.geometry, "screw")
    assert err["axis"] < 1.0 and 1e3 * err["point"] < 2.0, err
    assert err["pitch"] < 0.02, (err, result.geometry["pitch"])
    assert not result.poor
