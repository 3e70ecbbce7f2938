"""The kept pieces of a recording as RECON files, through the one RECON writer (hybridnav.data.recon).

A recording kept whole is `<recording>.hdf5`; a cut one is `<recording>#<k>.hdf5`, so the readers
name its pieces `<recording>#<k>` as they name the pieces they cut themselves. Each file is written
atomically, and a rerun replaces the pieces an earlier import of the same recording left.
"""

from __future__ import annotations

import glob
from pathlib import Path

from hybridnav.data.bags.resample import Frames
from hybridnav.data.recon import ReconRecord, write_recon
from hybridnav.types import CameraModel


def piece_record(frames: Frames, run: slice, jpegs: dict[int, bytes], camera: CameraModel, dt: float) -> ReconRecord:
    """One run of good frames as RECON arrays; optional streams stay None when the bag has no topic for them."""
    c = {k: v[run] for k, v in frames.columns.items()}
    return ReconRecord(
        position=c["position"],
        yaw=c["yaw"],
        jpeg=[jpegs[int(i)] for i in frames.image[run]],
        latlong=c["latlong"],
        linear_velocity=c["v"],
        angular_velocity=c["omega"],
        command_linear=c.get("cmd_v"),
        command_angular=c.get("cmd_omega"),
        roll=c.get("roll"),
        pitch=c.get("pitch"),
        camera=camera,
        dt=dt,
    )


def piece_paths(out: Path, name: str, pieces: int, whole: bool) -> list[Path]:
    if whole:
        return [out / f"{name}.hdf5"]
    return [out / f"{name}#{k}.hdf5" for k in range(pieces)]


def write_pieces(out: Path, name: str, records: list[ReconRecord], whole: bool) -> list[Path]:
    """Write every piece, then remove this recording's files from an earlier import that are not among them."""
    paths = piece_paths(out, name, len(records), whole)
    for path, rec in zip(paths, records):
        write_recon(path, rec)
    stale = {*out.glob(f"{glob.escape(name)}#*.hdf5"), out / f"{name}.hdf5"} - set(paths)
    for path in stale:
        path.unlink(missing_ok=True)
    return paths
