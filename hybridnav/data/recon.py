"""RECON's HDF5 schema (BADGR Jackal layout): the writer for our data, the reader for both.

One file is one trajectory. The keys are RECON's, so the reader takes real `recon_release/*.hdf5`
files unchanged, and files we generate open in any RECON tool. What RECON lacks and we have
(metric depth, the camera model, the world seed, the georeference, ground-truth poses) lives in
a group of its own, `hybridnav/`, which RECON tools ignore.

Images are JPEG bytes in a fixed-length bytes dataset, as in RECON. numpy strips trailing NULs
from such elements, which is harmless because a JPEG ends with the EOI marker FF D9. The reader
also takes variable-length bytes or uint8 arrays.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from hybridnav.data.files import dataset_files, usable_trajectories
from hybridnav.data.images import decode_jpeg, resize_depth, resize_rgb
from hybridnav.data.segments import cut, describe_cut, valid_latlon
from hybridnav.errors import HybridnavError, where
from hybridnav.interfaces import Dataset
from hybridnav.io import atomic_write
from hybridnav.types import CameraModel, GeoReference, Trajectory

log = logging.getLogger(__name__)

EXTRAS = "hybridnav"
COLLISION_KEYS = ("any", "physical", "close", "flipped", "stuck", "outside_geofence")
RECON_DT = 0.25  # BADGR/RECON record at about 4 Hz

# Published RECON camera (visualnav-transformer data_config.yaml): 640×480 pinhole, 0.95 m high,
# 0.45 m ahead of the base; camera z forward = robot x, camera x right = robot −y, y down = −z.
# Its lens distortion (k1 −0.038, k2 −0.010) is small and not modelled.
RECON_CAMERA = CameraModel(
    640,
    480,
    272.547,
    266.358,
    320.0,
    220.0,
    np.array([[0.0, 0.0, 1.0, 0.45], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.95], [0.0, 0.0, 0.0, 1.0]]),
)


@dataclass
class ReconRecord:
    """One file's arrays as stored (images still JPEG bytes), T rows each."""

    position: np.ndarray  # (T, 3) float64 odometry
    yaw: np.ndarray  # (T,)
    jpeg: list[bytes]  # images/rgb_left
    latlong: np.ndarray  # (T, 2) lat, lon degrees
    linear_velocity: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    command_linear: np.ndarray | None = None
    command_angular: np.ndarray | None = None
    collision: np.ndarray | None = None  # (T,) bool, collision/any
    stuck: np.ndarray | None = None  # (T,) bool, collision/stuck: sunk in or tipped over
    roll: np.ndarray | None = None  # (T,) rad, imu/roll: left side up > 0 (0 on flat ground)
    pitch: np.ndarray | None = None  # (T,) rad, imu/pitch: nose up > 0
    # Our extras (hybridnav/ group); None in real RECON files.
    depth: np.ndarray | None = None  # (T, H, W) metres at the JPEG's size
    camera: CameraModel | None = None  # at the JPEG's size
    georef: GeoReference | None = None
    world_seed: int | None = None
    true_pose: np.ndarray | None = None  # (T, 3) x, y, yaw ground truth
    dt: float = RECON_DT

    def __len__(self) -> int:
        return int(self.position.shape[0])


# key → (ReconRecord field, required)
_ARRAYS = {
    "jackal/position": ("position", True),
    "jackal/yaw": ("yaw", True),
    "gps/latlong": ("latlong", True),
    "jackal/linear_velocity": ("linear_velocity", False),
    "jackal/angular_velocity": ("angular_velocity", False),
    "commands/linear_velocity": ("command_linear", False),
    "commands/angular_velocity": ("command_angular", False),
    "collision/any": ("collision", False),
    "collision/stuck": ("stuck", False),
    "imu/roll": ("roll", False),
    "imu/pitch": ("pitch", False),
    f"{EXTRAS}/depth": ("depth", False),
    f"{EXTRAS}/true_pose": ("true_pose", False),
}
IMAGES = "images/rgb_left"


def write_recon(path: str | Path, rec: ReconRecord) -> None:
    """Write one trajectory atomically (temp file + rename), so a killed job leaves no half file."""
    n = len(rec)
    if len(rec.jpeg) != n:
        raise ValueError(f"{len(rec.jpeg)} images for {n} poses")

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f["jackal/position"] = np.asarray(rec.position, dtype=np.float64)
            f["jackal/yaw"] = np.asarray(rec.yaw, dtype=np.float64)
            zeros = np.zeros(n)
            f["jackal/linear_velocity"] = zeros if rec.linear_velocity is None else rec.linear_velocity
            f["jackal/angular_velocity"] = zeros if rec.angular_velocity is None else rec.angular_velocity
            f["commands/linear_velocity"] = zeros if rec.command_linear is None else rec.command_linear
            f["commands/angular_velocity"] = zeros if rec.command_angular is None else rec.command_angular
            width = max((len(b) for b in rec.jpeg), default=1)
            f.create_dataset(IMAGES, data=np.array(rec.jpeg, dtype=f"S{width}"))
            f["gps/latlong"] = np.asarray(rec.latlong, dtype=np.float64)
            f["gps/is_fixed"] = valid_latlon(rec.latlong)
            hit = np.zeros(n, dtype=bool) if rec.collision is None else np.asarray(rec.collision, dtype=bool)
            stuck = np.zeros(n, dtype=bool) if rec.stuck is None else np.asarray(rec.stuck, dtype=bool)
            flags = {"any": hit | stuck, "physical": hit, "stuck": stuck}  # MuJoCo contacts and the world's sinkage
            for key in COLLISION_KEYS:  # the other RECON flags have no source here
                f[f"collision/{key}"] = flags.get(key, np.zeros(n, dtype=bool))
            for key, values in (("imu/roll", rec.roll), ("imu/pitch", rec.pitch)):
                if values is not None:
                    f[key] = np.asarray(values, dtype=np.float64)
            g = f.create_group(EXTRAS)
            g.attrs["dt"] = float(rec.dt)
            if rec.depth is not None:
                g.create_dataset(
                    "depth",
                    data=np.asarray(rec.depth, dtype=np.float16),
                    chunks=(1, *rec.depth.shape[1:]),
                    # Not lzf: liblzf leaves its hash table uninitialised, so the same frames compressed to other
                    # bytes in another run. zlib's output is a function of its input; with the byte shuffle it is
                    # also smaller, at a slightly slower read (docs/reproducing.md, "Runs that repeat").
                    compression="gzip",
                    compression_opts=1,
                    shuffle=True,
                )
            if rec.true_pose is not None:
                g["true_pose"] = np.asarray(rec.true_pose, dtype=np.float64)
            if rec.camera is not None:
                g.attrs["camera"] = json.dumps(rec.camera.to_dict())
            if rec.georef is not None:
                g.attrs["georef"] = json.dumps({"lat0": rec.georef.lat0, "lon0": rec.georef.lon0})
            if rec.world_seed is not None:
                g.attrs["world_seed"] = int(rec.world_seed)

    atomic_write(Path(path), write)


def _jpeg_bytes(element: object) -> bytes:
    if isinstance(element, bytes):
        return element
    return np.asarray(element).tobytes()


def _attr_json(path: Path, group: h5py.Group, key: str) -> dict | None:
    if key not in group.attrs:
        return None
    try:
        return json.loads(group.attrs[key])
    except (TypeError, ValueError) as exc:
        raise HybridnavError(
            f"{where(path, f'{EXTRAS}.attrs[{key}]')}: not valid JSON ({exc}); rewrite the file "
            "with `hybridnav data generate`"
        ) from exc


def read_recon(path: str | Path) -> ReconRecord:
    """The arrays of one file, checked for presence and length; bad files raise HybridnavError."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise HybridnavError(
            f"{path}: not a readable HDF5 file (truncated or another format: {exc}); "
            "re-copy or re-generate it, or remove it from the dataset"
        ) from exc
    key = "/"
    try:
        with f:
            fields: dict[str, object] = {}
            for key, (name, required) in _ARRAYS.items():
                if key in f:
                    fields[name] = f[key][()]
                elif required:
                    raise HybridnavError(
                        f"{where(path, key)}: missing key; a RECON file needs jackal/position, "
                        f"jackal/yaw, {IMAGES} and gps/latlong"
                    )
            key = IMAGES
            if IMAGES not in f:
                raise HybridnavError(f"{where(path, IMAGES)}: missing key; a RECON file needs its front images there")
            fields["jpeg"] = [_jpeg_bytes(e) for e in f[IMAGES][()]]
            g = f.get(EXTRAS)
            if g is not None:
                key = f"{EXTRAS}.attrs"
                cam, geo = _attr_json(path, g, "camera"), _attr_json(path, g, "georef")
                try:
                    fields["camera"] = None if cam is None else CameraModel.from_dict(cam)
                    fields["georef"] = None if geo is None else GeoReference(float(geo["lat0"]), float(geo["lon0"]))
                except (KeyError, TypeError, ValueError) as exc:
                    raise HybridnavError(
                        f"{where(path, key)}: camera/georef attribute lacks {exc}; rewrite the "
                        "file with `hybridnav data generate`"
                    ) from exc
                fields["world_seed"] = int(g.attrs["world_seed"]) if "world_seed" in g.attrs else None
                fields["dt"] = float(g.attrs.get("dt", RECON_DT))
    except HybridnavError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise HybridnavError(
            f"{where(path, key)}: unreadable ({exc}); the file is probably truncated, re-copy or re-generate it"
        ) from exc
    rec = ReconRecord(**fields)  # type: ignore[arg-type]
    _check_shapes(path, rec)
    return rec


def _check_shapes(path: Path, rec: ReconRecord) -> None:
    n = len(rec)
    expect = {
        "jackal/position": (rec.position, (n, 3)),
        "jackal/yaw": (rec.yaw, (n,)),
        "gps/latlong": (rec.latlong, (n, 2)),
    }
    for key, (arr, shape) in expect.items():
        if arr.shape != shape:
            raise HybridnavError(
                f"{where(path, key)}: shape {arr.shape}, expected {shape} to match "
                "jackal/position; the file is inconsistent, re-generate it"
            )
    for key, (name, _) in _ARRAYS.items():
        arr = getattr(rec, name)
        if arr is not None and arr.shape[0] != n:
            raise HybridnavError(
                f"{where(path, key)}: {arr.shape[0]} rows, expected {n} (jackal/position); re-generate the file"
            )
    if len(rec.jpeg) != n:
        raise HybridnavError(
            f"{where(path, IMAGES)}: {len(rec.jpeg)} images, expected {n} (jackal/position); re-generate the file"
        )
    if rec.depth is not None and rec.depth.ndim != 3:
        raise HybridnavError(f"{where(path, EXTRAS + '/depth')}: shape {rec.depth.shape}, expected (T, H, W)")


def record_to_trajectories(
    path: Path, name: str, rec: ReconRecord, width: int, height: int, min_frames: int
) -> list[Trajectory]:
    """Decode and resize to the model size; bad rows split the trajectory (see segments.py)."""
    n = len(rec)
    decoded = [decode_jpeg(b) for b in rec.jpeg]
    shapes = [im.shape for im in decoded if im is not None]
    if not shapes:
        raise HybridnavError(f"{where(path, IMAGES)}: no image decodes as a colour JPEG; the file is corrupt")
    # The file's own image size is the one most of its frames have; others are corrupt frames.
    sizes, counts = np.unique(np.array(shapes), axis=0, return_counts=True)
    src_h, src_w, _ = (int(v) for v in sizes[int(np.argmax(counts))])
    image_ok = np.array([im is not None and im.shape == (src_h, src_w, 3) for im in decoded])
    if rec.depth is not None and rec.depth.shape[1:] != (src_h, src_w):
        raise HybridnavError(
            f"{where(path, EXTRAS + '/depth')}: depth is {rec.depth.shape[1:]} but images are "
            f"{(src_h, src_w)}; re-generate the file"
        )
    gnss_ok = valid_latlon(rec.latlong)
    pose_ok = np.all(np.isfinite(rec.position[:, :2]), axis=1) & np.isfinite(rec.yaw)
    blank = np.zeros((height, width, 3), dtype=np.uint8)
    images = np.stack([resize_rgb(im, width, height) if ok else blank for im, ok in zip(decoded, image_ok)])
    depth = None
    if rec.depth is not None:
        depth = np.stack([resize_depth(d, width, height) for d in rec.depth])
    camera = (rec.camera or RECON_CAMERA.resized(src_w, src_h)).resized(width, height)
    traj = Trajectory(
        name=name,
        images=images,
        positions=np.asarray(rec.position[:, :2], dtype=np.float64),
        yaw=np.asarray(rec.yaw, dtype=np.float64),
        gnss=np.asarray(rec.latlong, dtype=np.float64),
        camera=camera,
        dt=rec.dt,
        depth=depth,
        georef=rec.georef,
        source=str(path),
    )
    valid = image_ok & gnss_ok & pose_ok
    pieces = cut(traj, valid, min_frames)
    if not np.all(valid) or len(pieces) != 1:
        problems = {
            f"NaN/invalid {'gps/latlong'}": int(np.sum(~gnss_ok)),
            "non-finite jackal/position or jackal/yaw": int(np.sum(~pose_ok)),
            f"undecodable or {src_w}x{src_h}-mismatched {IMAGES}": int(np.sum(~image_ok)),
        }
        if not any(problems.values()):
            problems = {f"trajectory shorter than {min_frames}": n}
        log.warning(describe_cut(str(path), n, problems, pieces, min_frames))
    return pieces


class ReconDataset(Dataset):
    """RECON-schema HDF5: one file, or every *.hdf5/*.h5 under a directory (sorted, recursive).

    A bad file in a directory is skipped with a one-line warning; a bad single file, or a
    directory where nothing is usable, is a HybridnavError.
    """

    patterns: tuple[str, ...] = ("*.hdf5", "*.h5")

    def __init__(
        self, path: str, image_width: int = 128, image_height: int = 96, min_frames: int = 2, max_files: int = 0
    ) -> None:
        """max_files > 0 reads only the first files in sorted order (a RECON subset that fits in memory)."""
        self.path = Path(path)
        self.image_width = image_width
        self.image_height = image_height
        self.min_frames = max(1, min_frames)
        self.files = dataset_files(self.path, self.patterns, "RECON .hdf5")
        if max_files > 0:
            self.files = self.files[:max_files]

    def _name(self, file: Path) -> str:
        root = self.path if self.path.is_dir() else file.parent
        return file.relative_to(root).with_suffix("").as_posix()

    def load(self, file: Path) -> list[Trajectory]:
        rec = read_recon(file)
        return record_to_trajectories(file, self._name(file), rec, self.image_width, self.image_height, self.min_frames)

    def trajectories(self) -> Iterator[Trajectory]:
        return usable_trajectories(
            self.files,
            self.load,
            f"{self.path}: no usable trajectories (all shorter than "
            f"{self.min_frames} frames); record longer ones or lower min_frames",
        )
