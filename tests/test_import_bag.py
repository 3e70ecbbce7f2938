"""`hybridnav data import-bag`: bags written here with rosbags' own writers (no ROS install) and imported back.

The recording is a robot on a circle with analytic pose, so every imported frame can be checked
against the truth at its image's stamp: odometry at 20 Hz, a 12 Hz camera with 1.2 s of dropped frames,
GNSS at 5 Hz with a stretch of bad fixes, an IMU at 50 Hz and commands at 10 Hz.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags import rosbag1, rosbag2
from rosbags.typesys import Stores, get_typestore

from hybridnav.cli.main import main
from hybridnav.data.bags.camera import undistorter
from hybridnav.data.bags.topics import TopicsFile, load_topics
from hybridnav.data.images import decode_jpeg
from hybridnav.data.recon import ReconDataset, read_recon
from hybridnav.errors import HybridnavError
from hybridnav.types import GeoReference

T0 = 1_700_000_000.0
DURATION = 14.0
R, W = 5.0, 0.2  # circle radius (m) and turn rate (rad/s): 1 m/s
GAP = (5.0, 6.2)  # no camera images in this stretch (s)
BAD_GNSS = (9.0, 9.8)  # fixes here have no fix / a 30 m deviation
GEO = GeoReference(47.0, 8.0)
SIZE = (64, 48)
K = [40.0, 0.0, 32.0, 0.0, 40.0, 24.0, 0.0, 0.0, 1.0]
ROLL, PITCH_UP = 0.05, 0.1
CAM_TO_ROBOT = [0, 0, 1, 0.3, -1, 0, 0, 0, 0, -1, 0, 0.5, 0, 0, 0, 1]
TOPICS = {
    "camera": "/camera/image",
    "camera_info": "/camera/camera_info",
    "odometry": "/odom",
    "gnss": "/gps/fix",
    "imu": "/imu/data",
    "cmd_vel": "/cmd_vel",
}


def pose(t: float) -> tuple[float, float, float]:
    """x, y, yaw at t seconds into the recording."""
    return R * math.cos(W * t), R * math.sin(W * t), W * t + math.pi / 2


def image(j: int) -> np.ndarray:
    """Camera image j: smooth (so JPEG keeps it) and unlike its neighbours."""
    yy, xx = np.mgrid[0 : SIZE[1], 0 : SIZE[0]].astype(np.float64)
    rgb = np.stack(
        [
            128 + 100 * np.sin(xx / 8 + 0.5 * j),
            128 + 100 * np.cos(yy / 6 + 0.3 * j),
            np.full_like(xx, 30 + j % 20 * 10),
        ],
        axis=-1,
    )
    return rgb.astype(np.uint8)


def build(ts: Any, typename: str, **given: Any) -> Any:
    """A message with every field not given at its zero value (nested fields may be given as dicts)."""
    values = {}
    for name, (kind, desc) in ts.fielddefs[typename][1]:
        value = given.get(name)
        if kind == 1:  # a scalar
            if value is None:
                value = "" if desc[0] == "string" else 0.0 if "float" in desc[0] else 0
        elif kind == 2:  # a nested message
            value = build(ts, desc, **(value or {}))
        elif desc[0][0] == 2:  # a sequence of messages
            value = value or []
        else:  # an array or sequence of numbers
            size = desc[1] if kind == 3 else 0
            value = np.zeros(size, dtype=desc[0][1][0]) if value is None else np.asarray(value, dtype=desc[0][1][0])
        values[name] = value
    return ts.types[typename](**values)


def header(t: float, frame: str = "odom") -> dict:
    sec = int(t)
    return {"stamp": {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}, "frame_id": frame}


def quaternion(roll: float, pitch: float, yaw: float) -> dict:
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return {
        "w": cr * cp * cy + sr * sp * sy,
        "x": sr * cp * cy - cr * sp * sy,
        "y": cr * sp * cy + sr * cp * sy,
        "z": cr * cp * sy - sr * sp * cy,
    }


def recording(
    ts: Any,
    compressed: bool,
    gnss_bad: str,
    picture: Callable[[int], np.ndarray] = image,
    intrinsics: list[float] = K,
    lens: tuple[str, list[float]] = ("plumb_bob", [0.0] * 5),
) -> list[tuple[str, str, float, Any]]:
    """(topic, type, time, message) of the whole recording; image j is picture(j), through intrinsics and lens."""
    height, width = picture(0).shape[:2]
    msgs = []
    for k in range(int(DURATION * 20) + 1):
        t = 0.05 + k / 20  # odometry starts after the camera, so frames fall between images
        x, y, yaw = pose(t)
        odom = build(
            ts,
            "nav_msgs/msg/Odometry",
            header=header(T0 + t),
            pose={"pose": {"position": {"x": x, "y": y}, "orientation": quaternion(0, 0, yaw)}},
            twist={"twist": {"linear": {"x": R * W}, "angular": {"z": W}}},
        )
        msgs.append((TOPICS["odometry"], "nav_msgs/msg/Odometry", t, odom))
    for j in range(int(DURATION * 12) + 1):
        t = j / 12
        if GAP[0] <= t < GAP[1]:
            continue
        h = header(T0 + t, "camera_optical")
        if compressed:
            ok, buf = cv2.imencode(".png", cv2.cvtColor(picture(j), cv2.COLOR_RGB2BGR))
            msg = build(ts, "sensor_msgs/msg/CompressedImage", header=h, format="png", data=buf.reshape(-1))
            kind = "sensor_msgs/msg/CompressedImage"
        else:
            raw = picture(j).reshape(-1)
            msg = build(
                ts, "sensor_msgs/msg/Image", header=h, height=height, width=width, encoding="rgb8",
                step=width * 3, data=raw,
            )  # fmt: skip
            kind = "sensor_msgs/msg/Image"
        msgs.append((TOPICS["camera"], kind, t, msg))
        d, k_name = ("D", "K") if "D" in ts.types["sensor_msgs/msg/CameraInfo"].__dataclass_fields__ else ("d", "k")
        info = build(
            ts, "sensor_msgs/msg/CameraInfo", header=h, height=height, width=width,
            distortion_model=lens[0], **{d: lens[1], k_name: intrinsics},
        )  # fmt: skip
        msgs.append((TOPICS["camera_info"], "sensor_msgs/msg/CameraInfo", t, info))
    for k in range(int(DURATION * 5) + 1):
        t = 0.02 + k / 5
        lat, lon = GEO.to_latlon(np.array(pose(t)[:2]))
        bad = BAD_GNSS[0] <= t < BAD_GNSS[1]
        status = -1 if bad and gnss_bad == "status" else 0
        var = 900.0 if bad and gnss_bad == "covariance" else 1.0
        fix = build(
            ts, "sensor_msgs/msg/NavSatFix", header=header(T0 + t), status={"status": status},
            latitude=lat, longitude=lon, position_covariance=np.diag([var, var, 4.0]).reshape(-1),
            position_covariance_type=2,
        )  # fmt: skip
        msgs.append((TOPICS["gnss"], "sensor_msgs/msg/NavSatFix", t, fix))
    for k in range(int(DURATION * 50) + 1):
        t = k / 50
        imu = build(ts, "sensor_msgs/msg/Imu", header=header(T0 + t), orientation=quaternion(ROLL, -PITCH_UP, 0))
        msgs.append((TOPICS["imu"], "sensor_msgs/msg/Imu", t, imu))
    for k in range(int(DURATION * 10) + 1):
        twist = build(ts, "geometry_msgs/msg/Twist", linear={"x": 0.9}, angular={"z": 0.1})
        msgs.append((TOPICS["cmd_vel"], "geometry_msgs/msg/Twist", k / 10, twist))
    return sorted(msgs, key=lambda m: m[2])


def write_bag(path: Path, ros: int, msgs: list[tuple[str, str, float, Any]], ts: Any, mcap: bool = False) -> Path:
    """A ROS 1 .bag file or a ROS 2 bag folder (sqlite3, or MCAP) holding msgs."""
    storage = rosbag2.StoragePlugin.MCAP if mcap else rosbag2.StoragePlugin.SQLITE3
    writer = rosbag1.Writer(path) if ros == 1 else rosbag2.Writer(path, version=9, storage_plugin=storage)
    serialize = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    with writer:
        conns: dict[str, Any] = {}
        for topic, kind, t, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, kind, typestore=ts)
            writer.write(conns[topic], int((T0 + t) * 1e9), serialize(msg, kind))
    return path


def tf_static(ts: Any) -> tuple[str, str, float, Any]:
    """base_link → camera_optical as one /tf_static message (the ROS 2 bag's way of giving the camera pose)."""
    m = np.asarray(CAM_TO_ROBOT, dtype=np.float64).reshape(4, 4)
    # The rotation [[0,0,1],[-1,0,0],[0,-1,0]] as a quaternion.
    q = {"w": 0.5, "x": -0.5, "y": 0.5, "z": -0.5}
    transform = {"translation": {"x": m[0, 3], "y": m[1, 3], "z": m[2, 3]}, "rotation": q}
    ts_msg = build(
        ts, "geometry_msgs/msg/TransformStamped", header=header(T0, "base_link"), child_frame_id="camera_optical",
        transform=transform,
    )  # fmt: skip
    return "/tf_static", "tf2_msgs/msg/TFMessage", 0.0, build(ts, "tf2_msgs/msg/TFMessage", transforms=[ts_msg])


def topics_file(path: Path, **overrides: Any) -> Path:
    def toml(v: Any) -> str:
        return "[" + ", ".join(map(str, v)) + "]" if isinstance(v, list) else f'"{v}"' if isinstance(v, str) else str(v)

    table = {**TOPICS, "camera_to_robot": CAM_TO_ROBOT, **overrides}
    path.write_text("".join(f"{k} = {toml(v)}\n" for k, v in table.items() if v is not None), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[int, Path]:
    root = tmp_path_factory.mktemp("bags")
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    ros2_msgs = [tf_static(ros2), *recording(ros2, compressed=True, gnss_bad="covariance")]
    return {
        1: write_bag(root / "drive1.bag", 1, recording(ros1, compressed=False, gnss_bad="status"), ros1),
        2: write_bag(root / "drive2", 2, ros2_msgs, ros2),
        3: write_bag(root / "drive3", 2, ros2_msgs, ros2, mcap=True),
    }


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("bag", [1, 2, 3], ids=["ros1", "ros2-sqlite3", "ros2-mcap"])
def test_a_bag_imports_back_to_its_recording(bag: int, bags: dict[int, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    code, stdout, err = run(
        ["data", "import-bag", str(bags[bag]), "--topics", str(topics_file(tmp_path / "t.toml")), "--out", str(out)],
        capsys,
    )
    assert code == 0, err
    name = f"drive{bag}"
    assert sorted(p.name for p in out.iterdir()) == [f"{name}#{k}.hdf5" for k in range(3)]
    assert "dropped frames" in stdout and "at 5.0 s" in stdout
    assert ("GNSS status: no fix" if bag == 1 else "GNSS standard deviation over 10 m") in stdout
    assert ("camera_to_robot" if bag == 1 else "/tf_static") in stdout

    frame_times = np.arange(int(DURATION * 12) + 1) / 12
    originals = [image(j) for j in range(frame_times.size)]
    for path in sorted(out.iterdir()):
        rec = read_recon(path)
        assert rec.dt == 0.25
        assert rec.camera is not None and rec.camera.fx == 40.0
        np.testing.assert_allclose(rec.camera.cam_to_robot, np.reshape(CAM_TO_ROBOT, (4, 4)), atol=1e-9)
        shown = []
        for i, jpeg in enumerate(rec.jpeg):
            got = decode_jpeg(jpeg).astype(np.int16)
            errors = [np.abs(got - o).mean() for o in originals]
            j = int(np.argmin(errors))
            assert errors[j] < 3.0, "an imported image matches none of the bag's"
            t = frame_times[j]
            shown.append(j)
            assert not (GAP[0] <= t < GAP[1])
            x, y, yaw = pose(t)  # the pose is the robot's at the image's own stamp
            np.testing.assert_allclose(rec.position[i, :2], [x, y], atol=1e-3)
            assert abs(math.remainder(rec.yaw[i] - yaw, 2 * math.pi)) < 1e-3
            gnss_xy = GEO.to_enu(rec.latlong[i])
            assert np.hypot(*(gnss_xy - [x, y])) <= R * W * 0.1 + 1e-3  # nearest 5 Hz fix: ≤ 0.1 s away
        np.testing.assert_allclose(rec.roll, ROLL, atol=1e-9)
        np.testing.assert_allclose(rec.pitch, PITCH_UP, atol=1e-9)
        np.testing.assert_allclose(rec.command_linear, 0.9)
        assert np.all(np.diff(shown) == 3), "frames are not 0.25 s (3 images at 12 Hz) apart"

    names = sorted(t.name for t in ReconDataset(str(out), image_width=32, image_height=24).trajectories())
    assert names == [f"{name}#{k}" for k in range(3)]


def test_a_rerun_replaces_the_earlier_pieces(bags: dict[int, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "drive1#7.hdf5").write_bytes(b"stale")
    code, _, err = run(
        ["data", "import-bag", str(bags[1]), "--topics", str(topics_file(tmp_path / "t.toml")), "--out", str(out)],
        capsys,
    )
    assert code == 0, err
    assert not (out / "drive1#7.hdf5").exists()


def _distorted(reference: np.ndarray, k: np.ndarray, d: np.ndarray, fisheye: bool) -> np.ndarray:
    """The reference pinhole image as the lens would see it: each distorted pixel samples its pinhole point."""
    h, w = reference.shape[:2]
    pts = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 1, 2).astype(np.float64)
    undo = cv2.fisheye.undistortPoints if fisheye else cv2.undistortPoints
    src = undo(pts, k, d, R=np.eye(3), P=k).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(reference, src[..., 0], src[..., 1], cv2.INTER_LINEAR)


DOTS_K = np.array([[200.0, 0, 160], [0, 200.0, 120], [0, 0, 1]])
DOTS = [(40.0, 40.0), (280.0, 50.0), (60.0, 200.0), (270.0, 190.0), (160.0, 120.0), (100.0, 150.0)]
LENSES = [("plumb_bob", [-0.25, 0.08, 0.001, -0.001, 0.0]), ("equidistant", [0.05, -0.02, 0.01, -0.003])]


def dots(distortion: tuple[str, list[float]] | None = None) -> np.ndarray:
    """A 320x240 grey image of Gaussian dots at DOTS through the DOTS_K pinhole, or through a distorting lens."""
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float64)
    reference = np.clip(sum(255 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / 8.0) for u, v in DOTS), 0, 255)
    reference = reference.astype(np.uint8)
    if distortion is None:
        return reference
    model, d = distortion
    return _distorted(reference, DOTS_K, np.asarray(d, dtype=np.float64), model == "equidistant")


def dot_offsets(img: np.ndarray) -> list[float]:
    """Distance (px) from each of DOTS to the brightness centroid of the window around it."""
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(np.float64)
    offsets = []
    for u, v in DOTS:
        win = (slice(int(v) - 6, int(v) + 7), slice(int(u) - 6, int(u) + 7))
        weight = img[win].astype(np.float64)
        total = weight.sum()
        cu, cv_ = ((weight * xx[win]).sum() / total, (weight * yy[win]).sum() / total) if total else (math.inf,) * 2
        offsets.append(math.hypot(cu - u, cv_ - v))
    return offsets


@pytest.mark.parametrize(("model", "d"), LENSES)
def test_a_distorted_image_undistorts_to_the_pinhole_reference(model: str, d: list[float]) -> None:
    distorted = dots((model, d))
    info = type("Info", (), {"k": DOTS_K.reshape(-1), "d": np.asarray(d), "distortion_model": model})()
    fixed = undistorter(Path("x.bag"), "/camera_info", info)(distorted)
    assert max(dot_offsets(distorted)) > 3.0, "the lens barely moves the dots: no test"
    assert max(dot_offsets(fixed)) < 1.0, model


@pytest.mark.parametrize(("model", "d"), LENSES)
def test_a_distorted_bag_is_imported_undistorted(model: str, d: list[float], tmp_path: Path, capsys) -> None:
    """Through the whole import: ROS 1's CameraInfo (upper-case D and K), JPEG, the stored pinhole model."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    seen = np.repeat(dots((model, d))[..., None], 3, axis=-1)
    msgs = recording(
        ts, False, "status", picture=lambda j: seen, intrinsics=DOTS_K.reshape(-1).tolist(), lens=(model, d)
    )
    bag = write_bag(tmp_path / "lens.bag", 1, msgs, ts)
    out = tmp_path / "out"
    code, _, err = run(
        ["data", "import-bag", str(bag), "--topics", str(topics_file(tmp_path / "t.toml")), "--out", str(out)], capsys
    )
    assert code == 0, err
    rec = read_recon(sorted(out.iterdir())[0])
    assert (rec.camera.width, rec.camera.height, rec.camera.fx, rec.camera.cx) == (320, 240, 200.0, 160.0)
    assert max(dot_offsets(decode_jpeg(rec.jpeg[0])[..., 1])) < 1.0


def _one_line_error(argv: list[str], capsys, out: Path) -> str:
    code, _, err = run(argv, capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("hybridnav: error: "), err
    assert not out.exists() or not any(out.iterdir()), "something was written"
    return err


def test_bad_bags_each_get_one_clear_line(bags: dict[int, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    topics = str(topics_file(tmp_path / "t.toml"))
    ts = get_typestore(Stores.ROS1_NOETIC)
    empty = write_bag(tmp_path / "empty.bag", 1, [], ts)
    err = _one_line_error(["data", "import-bag", str(empty), "--topics", topics, "--out", str(out)], capsys, out)
    assert "holds no messages" in err

    corrupt = tmp_path / "corrupt.bag"
    corrupt.write_bytes(bags[1].read_bytes()[:5000])
    err = _one_line_error(["data", "import-bag", str(corrupt), "--topics", topics, "--out", str(out)], capsys, out)
    assert "corrupt.bag: not a readable ROS bag" in err
    (tmp_path / "noise.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 8)
    err = _one_line_error(
        ["data", "import-bag", str(tmp_path / "noise.bag"), "--topics", topics, "--out", str(out)], capsys, out
    )
    assert "not a readable ROS bag" in err

    missing = str(topics_file(tmp_path / "m.toml", odometry="/odometry/filtred"))
    err = _one_line_error(["data", "import-bag", str(bags[1]), "--topics", missing, "--out", str(out)], capsys, out)
    assert "/odometry/filtred" in err and "key 'odometry'" in err and "closest in the bag: /odom" in err

    wrong = str(topics_file(tmp_path / "w.toml", odometry="/cmd_vel"))
    err = _one_line_error(["data", "import-bag", str(bags[1]), "--topics", wrong, "--out", str(out)], capsys, out)
    assert "geometry_msgs/msg/Twist is not supported for key 'odometry'" in err

    no_pose = str(topics_file(tmp_path / "p.toml", camera_to_robot=None))
    err = _one_line_error(["data", "import-bag", str(bags[1]), "--topics", no_pose, "--out", str(out)], capsys, out)
    assert "/tf_static has no transform from 'base_link' to the camera frame 'camera_optical'" in err
    assert "give camera_to_robot" in err

    # A good bag before a bad one: the bad one is found before anything is written.
    err = _one_line_error(
        ["data", "import-bag", str(bags[1]), str(empty), "--topics", topics, "--out", str(out)], capsys, out
    )
    assert "empty.bag" in err


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        ({"camera_topic": "/x"}, "unknown key 'camera_topic'; accepted keys: camera, camera_info"),
        ({"rate_hz": 0}, "key 'rate_hz' must be in (0, 30]"),
        ({"rate_hz": "4"}, "key 'rate_hz' must be float"),
        ({"gnss": None}, "missing required key 'gnss'"),
        ({"image_tolerance_s": 0.2}, "image_tolerance_s = 0.2 must be under half a frame"),
        ({"camera_to_robot": [1, 0, 0]}, "camera_to_robot has 3 numbers, expected 16"),
    ],
)
def test_a_bad_topics_file_names_the_file_and_key(tmp_path: Path, overrides: dict, expected: str) -> None:
    path = topics_file(tmp_path / "t.toml", **overrides)
    with pytest.raises(HybridnavError) as exc:
        load_topics(path)
    assert str(path) in str(exc.value) and expected in str(exc.value)
    assert "\n" not in str(exc.value)


def test_the_topics_defaults_are_the_papers() -> None:
    topics = TopicsFile(camera="/c", camera_info="/ci", odometry="/o", gnss="/g")
    assert topics.rate_hz == 4.0 and topics.transform() is None


def test_help_names_the_keys_and_the_reference_is_in_the_docs(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        main(["data", "import-bag", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for key in ("camera, camera_info, odometry, gnss, imu, cmd_vel, rate_hz", "--keys"):
        assert key in text
    code, table, _ = run(["data", "import-bag", "--keys"], capsys)
    assert code == 0 and "| `rate_hz` | float | `4.0` |" in table
    doc = (Path(__file__).resolve().parents[1] / "docs" / "data.md").read_text(encoding="utf-8")
    assert table.strip() in doc, "docs/data.md's key table is stale; paste `hybridnav data import-bag --keys`"
    example = doc.split("```toml\n")[1].split("```")[0]
    (tmp_path / "example.toml").write_text(example, encoding="utf-8")
    assert load_topics(tmp_path / "example.toml").transform()[0, 3] == 0.45


def test_a_quick_model_trains_on_imported_bags_and_table1_scores_it(bags: dict[int, Path], tmp_path: Path) -> None:
    """The three bags are three recordings, as the split needs (train, validation, test); about 10 s."""
    data, ckpt, table = tmp_path / "data", tmp_path / "lbpm", tmp_path / "table"
    topics = str(topics_file(tmp_path / "t.toml"))
    assert main(["data", "import-bag", *map(str, bags.values()), "--topics", topics, "--out", str(data)]) == 0
    assert main(["train", "lbpm", "--data", str(data), "--out", str(ckpt), "--profile", "tiny"]) == 0
    assert main(["eval", "offline", "--data", str(data), "--models", f"lbpm={ckpt}", "--out", str(table)]) == 0
    assert "| lbpm |" in (table / "table1.md").read_text(encoding="utf-8")
