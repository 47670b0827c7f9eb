"""ROS bags and MCAP files: ROS 1 ``.bag`` files, ROS 2 bag directories (sqlite3 or MCAP
storage) and bare ``.mcap`` files, read with `rosbags <https://ternaris.gitlab.io/rosbags/>`_
(pure Python, no ROS installation).

Pose topics: ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``,
``nav_msgs/Odometry``, ``geometry_msgs/TransformStamped`` and ``tf2_msgs/TFMessage``
(``/tf``: the transform from ``parent_frame`` to ``child_frame``, i.e. the pose of the
child, the tool, in the parent, the world; only direct transforms, chains are not composed).
Wrench topics: ``geometry_msgs/WrenchStamped``, in the sensor frame by default
(``wrench_frame="body"``: the sensor's axes and origin are the tool frame of the pose
stream) or in world axes.  The clock is the header stamps (``clock="header"``; stamps that
are all zero fall back to the bag's receive times, with a warning) or the receive times
(``clock="receive"``).  Pose and wrench are put on the pose clock by
:func:`cinfer_jax.data.streams.align` (anti-aliasing filter, interpolation, gaps split the
recording).  Times are seconds since the first pose stamp.

A single candidate topic of each kind is picked automatically; none or several is a
one-line :class:`~cinfer_jax.data.demonstration.DemonstrationError` that lists the candidates
(:func:`list_topics`, ``cinfer topics FILE``).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from cinfer_jax.data.demonstration import GAP_FACTOR, DemonstrationError, RecordingWarning, from_arrays_split
from cinfer_jax.data.streams import align

POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": lambda m: m.pose,
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda m: m.pose.pose,
    "nav_msgs/msg/Odometry": lambda m: m.pose.pose,
}
TRANSFORM_TYPES = ("geometry_msgs/msg/TransformStamped", "tf2_msgs/msg/TFMessage")
WRENCH_TYPES = ("geometry_msgs/msg/WrenchStamped",)
CLOCKS = ("header", "receive")
_TFMESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms"


def _norm_type(msgtype: str) -> str:
    """``geometry_msgs/PoseStamped`` and ``geometry_msgs/msg/PoseStamped`` alike."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) >= 2 else msgtype


def _role(msgtype: str) -> str | None:
    t = _norm_type(msgtype)
    if t in POSE_TYPES or t in TRANSFORM_TYPES:
        return "pose"
    if t in WRENCH_TYPES:
        return "wrench"
    return None


def _frame(name: str) -> str:
    return name.lstrip("/")


class _Bag:
    """One opened recording: ``connections`` (topic, msgtype, id), ``messages(conns)``
    yielding ``(conn, receive_ns, msg)``.  Wraps rosbags' AnyReader, or its MCAP file
    reader for a bare ``.mcap`` file without ROS 2 ``metadata.yaml``."""

    def __init__(self, path):
        path = Path(path)
        if not path.exists():
            raise DemonstrationError(f"{path}: no such file or directory")
        try:
            import rosbags  # noqa: F401, PLC0415
        except ImportError:  # pragma: no cover
            raise DemonstrationError("reading bags needs the 'rosbags' package: pip install rosbags") from None
        self.path = path
        if path.is_file() and path.suffix in (".mcap", ".db3") and (path.parent / "metadata.yaml").exists():
            path = path.parent  # a storage file inside a ROS 2 bag: read the bag
        self.bare_mcap = path.is_file() and _head(path, 8) == b"\x89MCAP0\r\n"
        if path.is_dir() and not (path / "metadata.yaml").exists():
            raise DemonstrationError(f"{path}: is a directory without a ROS 2 metadata.yaml (expected a .bag file, "
                                     "a ROS 2 bag directory or an .mcap file)")
        self.source = path

    def __enter__(self):
        try:
            if self.bare_mcap:
                self._open_mcap()
            else:
                self._open_any()
        except DemonstrationError:
            raise
        except Exception as exc:  # rosbags' reader errors: one line
            raise DemonstrationError(f"{self.path}: cannot read as a ROS bag or MCAP file "
                                     f"({type(exc).__name__}: {_one_line(exc)})") from None
        return self

    def __exit__(self, *exc):
        try:
            self._close()
        except Exception:  # noqa: BLE001  (closing a half-open reader)
            pass
        return False

    def _open_any(self):
        from rosbags.highlevel import AnyReader  # noqa: PLC0415
        from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

        ros1 = self.source.is_file()
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            self.reader = AnyReader([self.source], default_typestore=store)
            self.reader.open()
        self.connections = list(self.reader.connections)
        self._deserialize = self.reader.deserialize
        self._close = self.reader.close

    def _open_mcap(self):
        from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat  # noqa: PLC0415
        from rosbags.rosbag2.storage_mcap import MCAPFile  # noqa: PLC0415
        from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore  # noqa: PLC0415

        mcap = MCAPFile(self.source)
        mcap.open()
        self._close = mcap.close
        if not mcap.channels:
            mcap.meta_scan()
        store = get_typestore(Stores.ROS2_HUMBLE)
        extra = {}
        for name, definition in mcap.get_schema_definitions().items():
            if name in store.types:
                continue
            try:
                if definition.format == MessageDefinitionFormat.IDL:
                    extra.update(get_types_from_idl(definition.data))
                else:
                    extra.update(get_types_from_msg(definition.data, name))
            except Exception:  # noqa: BLE001  (a type we do not need)
                pass
        if extra:
            try:
                store.register(extra)
            except Exception:  # noqa: BLE001
                pass
        none = MessageDefinition(MessageDefinitionFormat.NONE, "")
        self.connections = [Connection(cid, ch.topic, ch.schema, none, "", 0, ConnectionExtRosbag2(ch.message_encoding, []),
                                       None) for cid, ch in sorted(mcap.channels.items())]
        self._mcap = mcap
        self._deserialize = store.deserialize_cdr

    def raw(self, connections):
        """``(conn, receive_ns, rawdata)`` for the given connections, in time order."""
        if self.bare_mcap:
            yield from self._mcap.messages(connections)
        else:
            for conn, stamp, data in self.reader.messages(connections=connections):
                yield conn, stamp, data

    def messages(self, connections):
        for conn, stamp, data in self.raw(connections):
            yield conn, stamp, self._deserialize(data, conn.msgtype)


def _head(path: Path, n: int) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(n)
    except OSError:
        return b""


def _one_line(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def list_topics(path, tf_frames: bool = True) -> list[dict]:
    """Every topic: ``topic``, ``type``, ``count``, ``rate_hz`` (median, from receive
    times), ``role`` (``"pose"``, ``"wrench"`` or null) and, for ``/tf``-style topics, the
    ``frames`` (``"parent -> child"`` with counts) it carries."""
    rows = []
    with _Bag(path) as bag:
        by_topic: dict[str, list] = {}
        for conn in bag.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        for topic, conns in sorted(by_topic.items()):
            msgtype = _norm_type(conns[0].msgtype)
            times = np.array([stamp for _, stamp, _ in bag.raw(conns)], dtype=np.int64)
            row = {"topic": topic, "type": msgtype, "count": int(len(times)),
                   "rate_hz": float(1e9 / np.median(np.diff(times))) if len(times) > 1 and np.median(np.diff(times)) > 0
                   else None, "role": _role(msgtype)}
            if tf_frames and msgtype in TRANSFORM_TYPES:
                counts: dict[str, int] = {}
                for _, _, msg in bag.messages(conns):
                    for tr in (msg.transforms if msgtype.endswith("TFMessage") else [msg]):
                        key = f"{_frame(tr.header.frame_id)} -> {_frame(tr.child_frame_id)}"
                        counts[key] = counts.get(key, 0) + 1
                row["frames"] = counts
            rows.append(row)
    return rows


def _pick(path, rows: list[dict], role: str, topic: str | None, option: str) -> dict:
    candidates = [r for r in rows if r["role"] == role]
    listing = ", ".join(f"{r['topic']} ({r['type'].split('/')[-1]}, {r['count']} msgs)" for r in candidates) or "none"
    if topic is not None:
        match = [r for r in rows if r["topic"] == topic]
        if not match:
            raise DemonstrationError(f"{path}: no topic {topic!r}; {role} topics: {listing}")
        if match[0]["role"] != role:
            raise DemonstrationError(f"{path}: topic {topic} is {match[0]['type']}, not a {role} type; "
                                     f"{role} topics: {listing}")
        return match[0]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        kinds = ", ".join(sorted(POSE_TYPES) + list(TRANSFORM_TYPES)) if role == "pose" else ", ".join(WRENCH_TYPES)
        raise DemonstrationError(f"{path}: no {role} topic (looked for {kinds})")
    raise DemonstrationError(f"{path}: {len(candidates)} {role} topics, choose one with {option}: {listing}")


def _pick_frames(path, row: dict, parent: str | None, child: str | None) -> tuple[str, str]:
    pairs = [tuple(k.split(" -> ")) for k in row.get("frames", {})]
    match = [p for p in pairs if (parent is None or p[0] == _frame(parent)) and (child is None or p[1] == _frame(child))]
    listing = ", ".join(f"{a} -> {b}" for a, b in pairs) or "none"
    if len(match) == 1:
        return match[0]
    if not match:
        raise DemonstrationError(f"{path}: topic {row['topic']} has no transform "
                                 f"{parent or '*'} -> {child or '*'}; it has: {listing}")
    raise DemonstrationError(f"{path}: topic {row['topic']} has {len(match)} transforms, choose with "
                             f"--parent-frame/--child-frame (parent_frame=, child_frame=): {listing}")


def read_streams(path, pose_topic: str | None = None, wrench_topic: str | None = None, *,
                 parent_frame: str | None = None, child_frame: str | None = None, clock: str = "header") -> dict:
    """The raw streams of a recording as arrays (times in integer nanoseconds):
    ``pose_ns, position, quat (w, x, y, z), wrench_ns, force, moment`` and what was chosen."""
    if clock not in CLOCKS:
        raise DemonstrationError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
    rows = list_topics(path)
    pose_row = _pick(path, rows, "pose", pose_topic, "--pose-topic (pose_topic=)")
    frames = None
    if pose_row["type"] in TRANSFORM_TYPES:
        frames = _pick_frames(path, pose_row, parent_frame, child_frame)
    if wrench_topic is None and not any(r["role"] == "wrench" for r in rows):
        wrench_row = {"topic": None}  # no force/torque sensor: a pose-only recording
    else:
        wrench_row = _pick(path, rows, "wrench", wrench_topic, "--wrench-topic (wrench_topic=)")
    pose_ns, recv_p, pose = [], [], []
    wrench_ns, recv_w, wrench = [], [], []
    with _Bag(path) as bag:
        conns = [c for c in bag.connections if c.topic in (pose_row["topic"], wrench_row["topic"])]
        for conn, stamp, msg in bag.messages(conns):
            t = _norm_type(conn.msgtype)
            if conn.topic == wrench_row["topic"]:
                w = msg.wrench
                wrench_ns.append(_stamp_ns(msg.header))
                recv_w.append(stamp)
                wrench.append((w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z))
                continue
            if t in POSE_TYPES:
                p = POSE_TYPES[t](msg)
                pose_ns.append(_stamp_ns(msg.header))
                recv_p.append(stamp)
                pose.append((p.position.x, p.position.y, p.position.z,
                             p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z))
                continue
            for tr in (msg.transforms if t.endswith("TFMessage") else [msg]):
                if (_frame(tr.header.frame_id), _frame(tr.child_frame_id)) != frames:
                    continue
                a, r = tr.transform.translation, tr.transform.rotation
                pose_ns.append(_stamp_ns(tr.header))
                recv_p.append(stamp)
                pose.append((a.x, a.y, a.z, r.w, r.x, r.y, r.z))
    pose_ns, recv_p = np.array(pose_ns, dtype=np.int64), np.array(recv_p, dtype=np.int64)
    wrench_ns, recv_w = np.array(wrench_ns, dtype=np.int64), np.array(recv_w, dtype=np.int64)
    for name, stamps, recv in (("pose", pose_ns, recv_p), ("wrench", wrench_ns, recv_w)):
        if clock == "header" and len(stamps) and not stamps.any():
            warnings.warn(RecordingWarning(f"{path}: {name} header stamps are all zero; using the bag's receive times"),
                          stacklevel=2)
    if clock == "receive" or (len(pose_ns) and not pose_ns.any()):
        pose_ns = recv_p
    if clock == "receive" or (len(wrench_ns) and not wrench_ns.any()):
        wrench_ns = recv_w
    pose, wrench = np.array(pose, dtype=float).reshape(-1, 7), np.array(wrench, dtype=float).reshape(-1, 6)
    return {"pose_ns": pose_ns, "position": pose[:, :3], "quat": pose[:, 3:], "wrench_ns": wrench_ns,
            "force": wrench[:, :3], "moment": wrench[:, 3:], "pose_topic": pose_row["topic"],
            "wrench_topic": wrench_row["topic"], "frames": frames}


def load_bag(path, pose_topic: str | None = None, wrench_topic: str | None = None, *, wrench_frame: str = "body",
             parent_frame: str | None = None, child_frame: str | None = None, time_offset: float = 0.0,
             rate: float | None = None, clock: str = "header", gap_factor: float = GAP_FACTOR,
             return_report: bool = False, **kwargs):
    """A :class:`Demonstration` from a ROS 1 bag, a ROS 2 bag (sqlite3 or MCAP) or an MCAP
    file; see the module docstring.  ``time_offset`` (s) is added to the wrench stamps;
    ``rate`` (Hz) resamples onto a uniform clock instead of the pose stamps.  With
    ``return_report=True``: ``(demo, info)`` where ``info`` has the chosen topics and
    frames, the time origin (ns) and the :class:`~cinfer_jax.data.streams.AlignReport`."""

    streams = read_streams(path, pose_topic, wrench_topic, parent_frame=parent_frame, child_frame=child_frame,
                           clock=clock)
    if streams["wrench_topic"] is None:
        return _pose_only(path, streams, gap_factor, return_report, **kwargs)
    for name in ("pose", "wrench"):
        if len(streams[f"{name}_ns"]) < 3:
            raise DemonstrationError(f"{path}: {len(streams[f'{name}_ns'])} {name} messages on "
                                     f"{streams[f'{name}_topic']} (need at least 3)")
    origin = int(streams["pose_ns"].min())
    pose_t = (streams["pose_ns"] - origin) * 1e-9
    wrench_t = (streams["wrench_ns"] - origin) * 1e-9
    try:
        demo, report = align(pose_t, streams["position"], streams["quat"], wrench_t, streams["force"],
                             streams["moment"], wrench_frame=wrench_frame, time_offset=time_offset, rate=rate,
                             gap_factor=gap_factor, source=str(path), **kwargs)
    except DemonstrationError as exc:
        msg = str(exc)
        raise DemonstrationError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    if not return_report:
        return demo
    info = {"pose_topic": streams["pose_topic"], "wrench_topic": streams["wrench_topic"],
            "frames": list(streams["frames"]) if streams["frames"] else None, "time_origin_ns": origin,
            **report.to_dict()}
    return demo, info


def _pose_only(path, streams: dict, gap_factor: float, return_report: bool, **kwargs):
    """A bag with poses and no wrench topic: an all-zero wrench (every fit of it is
    kinematic and says so)."""
    if len(streams["pose_ns"]) < 3:
        raise DemonstrationError(f"{path}: {len(streams['pose_ns'])} pose messages on {streams['pose_topic']} "
                                 "(need at least 3)")
    order = np.argsort(streams["pose_ns"], kind="stable")
    origin = int(streams["pose_ns"].min())
    t = (streams["pose_ns"][order] - origin) * 1e-9
    zero = np.zeros((len(t), 3))
    try:
        demo = from_arrays_split(t, streams["position"][order], streams["quat"][order], zero, zero,
                                 gap_factor=gap_factor, source=str(path), **kwargs)
    except DemonstrationError as exc:
        raise DemonstrationError(f"{path}: {exc}") from None
    if not return_report:
        return demo
    rate = float(1.0 / np.median(np.diff(t))) if len(t) > 1 else float("nan")
    return demo, {"pose_topic": streams["pose_topic"], "wrench_topic": None,
                  "frames": list(streams["frames"]) if streams["frames"] else None, "time_origin_ns": origin,
                  "pose_rate_hz": rate, "wrench_rate_hz": None, "filter_samples": None}


def is_bag(path) -> bool:
    """Whether ``path`` looks like a bag or MCAP recording (not a CSV file)."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").exists()
    if path.suffix in (".bag", ".mcap", ".db3"):
        return True
    head = _head(path, 13)
    return head.startswith(b"\x89MCAP0\r\n") or head.startswith(b"#ROSBAG V2.0")


# --- writing (synthetic test recordings, `cinfer generate --out x.bag`) -------------------

BAG_FORMATS = ("ros1", "ros2-mcap", "ros2-sqlite3")


def write_bag(path, pose: tuple, wrench: tuple, *, format: str = "ros1", pose_topic: str = "/pose",
              wrench_topic: str = "/wrench", pose_type: str = "PoseStamped", parent_frame: str = "world",
              child_frame: str = "tool", sensor_frame: str = "ft_sensor", start_ns: int = 1_700_000_000 * 10**9) -> Path:
    """Write ``pose = (t, position, quat (w, x, y, z))`` and ``wrench = (t, force, moment)``
    (``None``: no wrench topic, a pose-only recording; times in seconds from ``start_ns``) with rosbags' own writers: ``format="ros1"`` (a
    ``.bag`` file), ``"ros2-mcap"`` or ``"ros2-sqlite3"`` (a ROS 2 bag directory).
    ``pose_type``: ``PoseStamped``, ``TransformStamped`` or ``tf`` (``/tf``-style
    ``TFMessage``).  Header stamps and receive times are the given times."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: PLC0415

    if format not in BAG_FORMATS:
        raise DemonstrationError(f"format must be one of {', '.join(BAG_FORMATS)}, got {format!r}")
    if pose_type not in ("PoseStamped", "TransformStamped", "tf"):
        raise DemonstrationError(f"pose_type must be PoseStamped, TransformStamped or tf, got {pose_type!r}")
    path = Path(path)
    ros1 = format == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in store.types:
        store.register(get_types_from_msg(_TFMESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vector3, Quaternion, Point = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"]
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    seq = [0]

    def header(ns, frame):
        stamp = Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))
        seq[0] += 1
        return Header(seq=seq[0], stamp=stamp, frame_id=frame) if ros1 else Header(stamp=stamp, frame_id=frame)

    def pose_msg(ns, p, q):
        quat = Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))
        if pose_type == "PoseStamped":
            return T["geometry_msgs/msg/PoseStamped"](header=header(ns, parent_frame), pose=T["geometry_msgs/msg/Pose"](
                position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=quat))
        tr = T["geometry_msgs/msg/TransformStamped"](header=header(ns, parent_frame), child_frame_id=child_frame,
                                                     transform=T["geometry_msgs/msg/Transform"](
                                                         translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                         rotation=quat))
        return tr if pose_type == "TransformStamped" else T["tf2_msgs/msg/TFMessage"](transforms=[tr])

    def wrench_msg(ns, f, m):
        return T["geometry_msgs/msg/WrenchStamped"](header=header(ns, sensor_frame), wrench=T["geometry_msgs/msg/Wrench"](
            force=Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
            torque=Vector3(x=float(m[0]), y=float(m[1]), z=float(m[2]))))

    pose_types = {"PoseStamped": "geometry_msgs/msg/PoseStamped", "TransformStamped": "geometry_msgs/msg/TransformStamped",
                  "tf": "tf2_msgs/msg/TFMessage"}
    events = [(int(start_ns + round(t * 1e9)), 0, i) for i, t in enumerate(np.asarray(pose[0]))] + \
             ([] if wrench is None else [(int(start_ns + round(t * 1e9)), 1, i) for i, t in enumerate(np.asarray(wrench[0]))])
    events.sort()
    if ros1:
        from rosbags.rosbag1 import Writer  # noqa: PLC0415

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415

        plugin = StoragePlugin.MCAP if format == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    with writer:
        conn_p = writer.add_connection(pose_topic, pose_types[pose_type], typestore=store)
        if wrench is not None:
            conn_w = writer.add_connection(wrench_topic, "geometry_msgs/msg/WrenchStamped", typestore=store)
        for ns, kind, i in events:
            if kind == 0:
                msg, conn, msgtype = pose_msg(ns, pose[1][i], pose[2][i]), conn_p, pose_types[pose_type]
            else:
                msg, conn, msgtype = wrench_msg(ns, wrench[1][i], wrench[2][i]), conn_w, "geometry_msgs/msg/WrenchStamped"
            writer.write(conn, ns, serialize(msg, msgtype))
    return path
