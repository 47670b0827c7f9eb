"""URDF and task-frame exports (cinfer_jax.export, issue 54 items 1-2), read back with
yourdfpy and PyYAML, and the CLI's --urdf / --task-frame.

What is compared: each URDF joint's axis in the world (its origin's rotation applied to
its ``<axis>``) and its origin point with the fitted geometry (0.1 deg, 0.1 mm; the
fitted point's distance from the joint's line for line-like joints), the joint type of
every registered model, the limits with the range the recording covered (computed here
independently), and the task frame's axes, selection and reaction force with what each
model's constraint allows (a table derived by hand below) and with the synthetic truth.
"""

from __future__ import annotations

import json
import math
import types
import warnings

import jax
import numpy as np
import pytest
import yaml
import yourdfpy
from scipy.spatial.transform import Rotation

import cinfer_jax as cj
from cinfer_jax import export
from cinfer_jax.cli import main
from cinfer_jax.data.io import save_csv
from cinfer_jax.inference.segmentation import Inference, Segment
from cinfer_jax.models import geometry_types as gt
from cinfer_jax.synthetic import generator as synthetic

from conftest import slow_beyond

FIT = dict(restarts=4, irls_iterations=5)
DEG, MM = 0.1, 1e-4  # the round-trip tolerances: 0.1 deg, 0.1 mm

# The URDF joint each model becomes (to_urdf's docstring says why); ball: a 3-revolute chain.
JOINT_TYPES = {"point_on_plane": ["planar"], "point_on_line": ["prismatic"], "planar": ["planar"],
               "planar_relaxed": ["planar"], "prismatic": ["prismatic"], "prismatic_relaxed": ["prismatic"],
               "axial": ["continuous"], "axial_relaxed": ["continuous"], "ball_joint": ["continuous"] * 3,
               "cylindrical": ["prismatic"], "screw": ["continuous"]}
NOT_REPRESENTABLE = {"screw", "cylindrical"}

# Free (position-controlled) task directions per model, derived from each constraint by
# hand (z along the normal / axis / line, origin where the reaction acts): a plane
# contact frees the slide in it and (point contact) every rotation about the contact;
# a planar joint locks the tilts; a line frees the slide along z; the axial-relaxed frame
# has x radial at the pose, so the tangent y and all rotations are free; a pivot frees the
# rotations; a screw's one DOF is rz with tz following (coupled).
FREE = {"point_on_plane": {"tx", "ty", "rx", "ry", "rz"}, "point_on_line": {"tz", "rx", "ry", "rz"},
        "planar": {"tx", "ty", "rz"}, "planar_relaxed": {"tx", "ty", "rx", "ry", "rz"}, "prismatic": {"tz"},
        "prismatic_relaxed": {"tz", "rx", "ry", "rz"}, "axial": {"rz"}, "axial_relaxed": {"ty", "rx", "ry", "rz"},
        "ball_joint": {"rx", "ry", "rz"}, "cylindrical": {"tz", "rz"}, "screw": {"rz"}}


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), a @ b))


def _line_distance(point, origin, direction) -> float:
    d = np.asarray(point, float) - np.asarray(origin, float)
    return float(np.linalg.norm(d - (d @ direction) * direction))


def _load(path, scene: bool = False) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(path), build_scene_graph=scene, load_meshes=False)


def _world_axis(joint) -> np.ndarray:
    return np.asarray(joint.origin)[:3, :3] @ np.asarray(joint.axis, float)


def _fitted_direction(geometry):
    for key in ("normal", "direction", "axis"):
        if key in geometry:
            return np.asarray(geometry[key], float) / np.linalg.norm(geometry[key])
    return None


def _fitted_point(geometry):
    if "normal" in geometry:
        n = np.asarray(geometry["normal"], float)
        return n / np.linalg.norm(n) * float(geometry["offset"]) / np.linalg.norm(n)
    return np.asarray(geometry.get("point", geometry.get("center")), float)


# -- rpy ---------------------------------------------------------------------------------------

def test_rpy_is_urdf_fixed_axis_xyz():
    """rpy_from_matrix inverts R = Rz(yaw) Ry(pitch) Rx(roll), checked against scipy's
    extrinsic "xyz" Euler angles (URDF's convention), gimbal lock included."""
    rng = np.random.default_rng(0)
    mats = list(Rotation.random(200, random_state=1).as_matrix())
    mats += [Rotation.from_euler("xyz", [0.3, s * math.pi / 2, -1.1]).as_matrix() for s in (1, -1)]
    for m in mats:
        rpy = export.rpy_from_matrix(m)
        np.testing.assert_allclose(Rotation.from_euler("xyz", rpy).as_matrix(), m, atol=1e-12)
        np.testing.assert_allclose(export.matrix_from_rpy(rpy), m, atol=1e-12)
    for _ in range(50):
        z = rng.normal(size=3)
        frame = export.direction_frame(z)
        np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
        assert np.linalg.det(frame) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(frame[:, 2], z / np.linalg.norm(z), atol=1e-15)
        assert abs(export.rpy_from_matrix(frame)[1]) < 1e-12  # x horizontal: no pitch
    np.testing.assert_allclose(export.direction_frame([0, 0, -2.0])[:, 2], [0, 0, -1.0])


# -- URDF: structure of every registered model -------------------------------------------------

def _synthetic_geometry(name: str, rng) -> dict:
    """A made-up geometry of the model's typed items (no fit): random directions and points."""
    out = {}
    for key, kind in cj.get_model(name).geometry_types.items():
        if isinstance(kind, gt.Direction):
            v = rng.normal(size=3)
            out[key] = v / np.linalg.norm(v)
        elif isinstance(kind, gt.Point):
            out[key] = rng.normal(scale=0.3, size=3)
        elif isinstance(kind, gt.Pitch):
            out[key] = np.array(0.004)
        elif isinstance(kind, gt.Radius):
            out[key] = np.array(0.12)
        else:
            out[key] = np.array(rng.normal(scale=0.3))
    return out


@pytest.mark.parametrize("name", cj.list_models())
def test_urdf_joint_of_every_model(name, tmp_path):
    """Every registered model maps to its URDF joint type (an unmapped new model fails
    here), read back by yourdfpy with the axis and point of the geometry; screw and
    cylindrical warn that URDF cannot represent them, the others do not."""
    geometry = _synthetic_geometry(name, np.random.default_rng(sum(map(ord, name))))
    result = types.SimpleNamespace(model=name, geometry=geometry, params={},
                                   uncertainty={"normal_deg": 0.5, "unidentified": []}, method="wrench")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = export.write_urdf(result, tmp_path / f"{name}.urdf")
    ours = [w for w in caught if issubclass(w.category, export.ExportWarning)]
    assert len(ours) == (name in NOT_REPRESENTABLE)
    if ours:
        assert name in str(ours[0].message)
    text = path.read_text()
    assert "standard errors: normal_deg = 0.5" in text
    urdf = _load(path)
    assert urdf.validate()
    joints = urdf.robot.joints
    assert [j.type for j in joints] == JOINT_TYPES[name]
    assert joints[0].parent == "world"
    point = _fitted_point(geometry)
    if name == "ball_joint":
        np.testing.assert_allclose(joints[0].origin[:3, 3], point, atol=1e-12)
        for j, axis in zip(joints, np.eye(3)):  # x, y, z through the pivot
            np.testing.assert_allclose(_world_axis(j), axis, atol=1e-12)
        assert [j.parent for j in joints[1:]] == [j.child for j in joints[:-1]]
        return
    direction = _fitted_direction(geometry)
    assert _angle_deg(_world_axis(joints[0]), direction) < 1e-9  # same sign, too
    assert _line_distance(point, joints[0].origin[:3, 3], direction) < 1e-12
    if JOINT_TYPES[name][0] == "prismatic":  # limits required; unknown without the recording
        assert (joints[0].limit.lower, joints[0].limit.upper) == (-export.UNBOUNDED_TRAVEL, export.UNBOUNDED_TRAVEL)


def test_urdf_of_an_inference_is_one_joint_per_segment(tmp_path):
    """An Inference's kept segments become one joint each under ``world``, each limited
    to the travel of its own samples (sliced from the recording by index)."""
    demo, truth = synthetic.generate("prismatic_relaxed", seed=3, config=synthetic.SyntheticConfig(duration=2.0))
    fit = types.SimpleNamespace(model="prismatic_relaxed", geometry=truth.geometry, params=truth.params,
                                uncertainty={}, method="wrench")
    selection = types.SimpleNamespace(fits={"prismatic_relaxed": fit})
    cuts = [(0, 90), (130, len(demo))]
    segments = [Segment(start_index=a, end_index=b, start_time=float(demo.time[a]), end_time=float(demo.time[b - 1]),
                        model="prismatic_relaxed", likelihoods={}, geometry=truth.geometry, selection=selection)
                for a, b in cuts]
    inference = Inference(segments=segments, rejected=[], force_threshold=1.0)
    urdf = _load(export.write_urdf(inference, tmp_path / "two.urdf", demo=demo))
    joints = urdf.robot.joints
    assert [j.parent for j in joints] == ["world", "world"] and len({j.name for j in joints}) == 2
    direction, point = _fitted_direction(truth.geometry), _fitted_point(truth.geometry)
    for joint, (a, b) in zip(joints, cuts):
        travel = (demo.position[a:b] - joint.origin[:3, 3]) @ direction
        assert joint.limit.lower == pytest.approx(travel.min(), abs=1e-12)
        assert joint.limit.upper == pytest.approx(travel.max(), abs=1e-12)
        assert _line_distance(point, joint.origin[:3, 3], direction) < 1e-12
    assert joints[0].limit.upper != pytest.approx(joints[1].limit.upper)
    frames = export.task_frame(inference, demo=demo)["segments"]
    assert [(s["start_time"], s["end_time"]) for s in frames] == [(s.start_time, s.end_time) for s in segments]


def test_a_selection_exports_its_chosen_fit():
    """A Selection exports the fit of the model it chose, not another candidate's; one
    that chose none is refused."""
    rng = np.random.default_rng(5)
    fits = {name: types.SimpleNamespace(model=name, geometry=_synthetic_geometry(name, rng), params={}, uncertainty={},
                                        method="wrench") for name in ("planar_relaxed", "prismatic_relaxed")}
    selection = types.SimpleNamespace(model="prismatic_relaxed", fits=fits, choices={"bic": "prismatic_relaxed"})
    assert export.to_urdf(selection) == export.to_urdf(fits["prismatic_relaxed"]) != export.to_urdf(fits["planar_relaxed"])
    with pytest.raises(ValueError, match="chose no model"):
        export.to_urdf(types.SimpleNamespace(model=None, fits=fits, choices={}))


# -- fits round-trip -----------------------------------------------------------------------------

_FITS: dict = {}


def _fit(name):
    if name not in _FITS:
        demo, truth = synthetic.generate(name, seed=1001)
        _FITS[name] = (demo, truth, cj.fit(demo, name, **FIT))
    return _FITS[name]


@pytest.mark.parametrize("name", slow_beyond(["planar_relaxed", "axial", "prismatic", "planar"],
                                             keep=("planar_relaxed",), expected_s=35))
def test_urdf_round_trip_of_a_fit(name, tmp_path):
    """The URDF of a fit, read back by yourdfpy: axis within 0.1 deg of the fitted one,
    the fitted point within 0.1 mm of the joint's line (plane: of its origin, on the
    plane); limits the range the recording covered; and yourdfpy's forward kinematics
    at a sample's joint value puts the child link where the body is (prismatic: the
    origin on the line; revolute: x towards the body origin)."""
    demo, truth, fit = _fit(name)
    path = export.write_urdf(fit, tmp_path / f"{name}.urdf", demo=demo)
    text = path.read_text()
    assert "standard errors: " in text and f"{next(iter(fit.uncertainty.values())):.4g}" in text
    urdf = _load(path, scene=True)
    (joint,) = urdf.robot.joints
    direction, point = _fitted_direction(fit.geometry), _fitted_point(fit.geometry)
    origin = joint.origin[:3, 3]
    assert _angle_deg(_world_axis(joint), direction) < DEG
    assert _angle_deg(direction, _fitted_direction(truth.geometry)) < 1.0 or \
        _angle_deg(-direction, _fitted_direction(truth.geometry)) < 1.0  # the fit itself is right
    if joint.type == "planar":
        assert np.linalg.norm(origin - point) < MM
        return
    assert _line_distance(point, origin, _world_axis(joint)) < MM
    expected = {"prismatic": "prismatic", "axial": "revolute"}[name]
    assert joint.type == expected
    if expected == "prismatic":
        travel = (demo.position - origin) @ direction
        values = travel
    else:  # the body's turn about the axis (orientations), offset by its first angle (positions)
        rel = demo.position[0] - origin
        start = math.atan2(rel @ joint.origin[:3, 1], rel @ joint.origin[:3, 0])
        rotations = Rotation.from_quat(demo.quat[:, [1, 2, 3, 0]])
        values = start + np.unwrap((rotations * rotations[0].inv()).as_rotvec() @ direction)
    assert joint.limit.lower == pytest.approx(values.min(), abs=0.01)
    assert joint.limit.upper == pytest.approx(values.max(), abs=0.01)
    for i in (0, len(demo) // 2, len(demo) - 1):
        urdf.update_cfg({joint.name: float(values[i])})
        pose = urdf.get_transform(joint.child, "world")
        if expected == "prismatic":
            assert np.linalg.norm(pose[:3, 3] - demo.position[i]) < 1e-3
        else:
            arm = demo.position[i] - pose[:3, 3]
            assert _angle_deg(pose[:3, 0], arm - (arm @ direction) * direction) < 0.5


# -- task frames -------------------------------------------------------------------------------

def _check_frame(seg, direction):
    axes = np.asarray(seg["axes"], float)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.cross(axes[0], axes[1]) @ axes[2] == pytest.approx(1.0, abs=1e-12)  # right-handed
    if direction is not None:
        np.testing.assert_allclose(axes[2], direction, atol=1e-9)
    model = cj.get_model(seg["model"])
    assert sum(seg["selection_matrix"]) == model.dof == 6 - model.num_equations == len(seg["position_controlled"])
    assert set(seg["position_controlled"]) == FREE[seg["model"]]
    assert set(seg["force_controlled"]) == set(export.DIRECTIONS) - FREE[seg["model"]]
    assert seg["decoupled"] == (seg["model"] != "screw")


def _moves(model, alpha, seg, name, eps=1e-4) -> float:
    """|phi| after moving the frame's pose by eps along / about task direction ``name``
    (rotations about the frame's origin)."""
    r, q = np.asarray(seg["pose"]["position"]), np.asarray(seg["pose"]["quat"])
    axes, origin = np.asarray(seg["axes"]), np.asarray(seg["origin"])
    i = export.DIRECTIONS.index(name)
    a = axes[i % 3]
    if i < 3:
        r2, q2 = r + eps * a, q
    else:
        rot = Rotation.from_rotvec(eps * a)
        r2 = origin + rot.apply(r - origin)
        q2 = export._quat_mul(export._quat_exp(eps * a), q)
    return float(np.max(np.abs(np.asarray(model.phi(jax.numpy.asarray(r2), jax.numpy.asarray(q2), alpha)))))


@pytest.mark.parametrize("name", slow_beyond(cj.list_models(), keep=("point_on_plane", "axial_relaxed", "screw"),
                                             expected_s=2))
def test_task_frame_of_every_model(name):
    """From a model's own parameters (its sampler's, no fit, no recording): the frame is
    orthonormal and right-handed with z the fitted direction, exactly the model's DOF
    directions are free, the table above; moving the pose along a free direction keeps
    phi = 0 to first order and along a constrained one breaks it; a screw's free twist
    is (0, 0, pitch, 0, 0, 1)."""
    model = cj.get_model(name)
    _, _, params = model.sampler(np.random.default_rng(7), np.arange(60) / 60.0, synthetic.SyntheticConfig())
    alpha = jax.jit(model.constrain)({k: np.asarray(v, float) for k, v in params.items()})
    geometry = {k: np.asarray(v) for k, v in jax.jit(model.geometry)(alpha).items()}
    result = types.SimpleNamespace(model=name, geometry=geometry, params=alpha)
    (seg,) = yaml.safe_load(yaml.safe_dump(export.task_frame(result)))["segments"]
    _check_frame(seg, _fitted_direction(geometry))
    assert seg["friction"] is None and "normal_force" not in seg  # no recording: said in the notes
    assert any("normal_force omitted" in n for n in seg["notes"])
    assert _moves(model, alpha, seg, "tx", 0.0) < 1e-12  # the pose is on the constraint
    for d in export.DIRECTIONS:
        if d in FREE[name] and name != "screw":
            assert _moves(model, alpha, seg, d) < 1e-6, d
        elif d not in FREE[name]:
            assert _moves(model, alpha, seg, d) > 1e-6, d
    if name == "screw":
        twist = np.asarray(seg["free_twists"][0])
        twist = twist / twist[5]
        np.testing.assert_allclose(twist, [0, 0, seg["pitch"], 0, 0, 1], atol=1e-9)


@pytest.mark.parametrize("name", slow_beyond(["planar_relaxed", "axial", "prismatic", "planar"],
                                             keep=("planar_relaxed",), expected_s=35))
def test_task_frame_of_a_fit(name, tmp_path):
    """A fit's task frame, written as YAML and loaded back: the frame checks above, and
    on the synthetic recording the reaction force and friction of its truth (mean
    multiplier magnitude of a plane's one reaction, friction coefficient 0.3)."""
    demo, truth, fit = _fit(name)
    path = export.write_task_frame(fit, tmp_path / f"{name}.yaml", demo=demo)
    loaded = yaml.safe_load(path.read_text())
    assert loaded["directions"] == list(export.DIRECTIONS) and loaded["frame"] == "world"
    (seg,) = loaded["segments"]
    assert seg["model"] == name and seg["start_time"] == demo.time[0] and seg["end_time"] == demo.time[-1]
    _check_frame(seg, _fitted_direction(fit.geometry))
    assert seg["normal_force"] > 0
    if name in ("planar_relaxed", "planar"):
        true_normal = float(np.mean(np.abs(truth.multipliers[:, 0])))
        assert seg["normal_force"] == pytest.approx(true_normal, rel=0.05)
        assert seg["friction"] == pytest.approx(synthetic.SyntheticConfig().friction, abs=0.03)
    if name == "axial":
        assert seg["friction"] is None


# -- CLI -----------------------------------------------------------------------------------------

def test_cli_fit_writes_urdf_and_task_frame(tmp_path, capsys):
    """``cinfer fit ... --urdf --task-frame`` write files that load, with the fit's axis
    and the recording's times; several recordings with --urdf / --task-frame are refused
    before any work."""
    demo, _, fit = _fit("planar_relaxed")
    csv = tmp_path / "rec.csv"
    save_csv(demo, csv)
    urdf, frame = tmp_path / "fit.urdf", tmp_path / "fit.yaml"
    assert main(["fit", str(csv), "--model", "planar_relaxed", "--restarts", "4", "--irls-iterations", "5",
                 "--urdf", str(urdf), "--task-frame", str(frame), "--quiet"]) == 0
    (joint,) = _load(urdf).robot.joints
    assert joint.type == "planar" and _angle_deg(_world_axis(joint), fit.geometry["normal"]) < DEG
    (seg,) = yaml.safe_load(frame.read_text())["segments"]
    assert seg["model"] == "planar_relaxed" and seg["end_time"] == pytest.approx(demo.time[-1], abs=1e-6)
    capsys.readouterr()
    for option in ("--urdf", "--task-frame"):
        assert main(["fit", str(csv), str(csv), "--model", "planar_relaxed", option, str(tmp_path / "x")]) == 2
        assert f"{option} takes one recording" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow(expected_s=20)
def test_cli_infer_writes_urdf_and_task_frame(tmp_path, capsys):
    """``cinfer infer ... --urdf --task-frame``: one joint and one task frame per kept
    segment, each under ``world``, matching the JSON's segments."""
    demo, _ = synthetic.generate("planar_relaxed", seed=1001, config=synthetic.SyntheticConfig(duration=3.0))
    csv = tmp_path / "rec.csv"
    save_csv(demo, csv)
    urdf, frame = tmp_path / "infer.urdf", tmp_path / "infer.yaml"
    code = main(["infer", str(csv), "--models", "planar_relaxed", "--segmentation", "force", "--urdf", str(urdf),
                 "--task-frame", str(frame), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    reported = [s for line in captured.out.splitlines() if line.startswith("{") for s in json.loads(line)["segments"]]
    joints = _load(urdf).robot.joints
    segments = yaml.safe_load(frame.read_text())["segments"]
    assert reported and len(joints) == len(segments) == len(reported)
    assert all(j.parent == "world" and j.type == "planar" for j in joints)
    for seg, json_seg, joint in zip(segments, reported, joints):
        assert (seg["model"], seg["start_time"], seg["end_time"]) == \
            (json_seg["model"], json_seg["start_time"], json_seg["end_time"])
        assert _angle_deg(_world_axis(joint), json_seg["geometry"]["normal"]) < DEG
        np.testing.assert_allclose(seg["axes"][2], json_seg["geometry"]["normal"], atol=1e-9)
