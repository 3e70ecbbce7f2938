"""`hybridnav replay`: shipped models over a generated recording and an imported bag, read back with rerun's reader.

The .rrd is listed by rerun's own CLI (`rerun rrd print`, the SDK's reader), and must hold the entities
docs/data.md names. Bad inputs are each one line before any model runs.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from test_bad_inputs import assert_refused, run_cli
from test_data import visualnav_dir
from test_import_bag import recording, topics_file, write_bag

from hybridnav.cli.main import main
from hybridnav.data.recon import write_recon
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.eval.offline.replay import ReplaySettings, path_errors, replay
from hybridnav.eval.offline.replay_views import image_strip
from hybridnav.pretrained import pretrained_dir
from hybridnav.types import CameraModel

GENERATE = ["--worlds", "1", "--steps", "24", "--seed", "5", "--trajectories-per-world", "1"]
ENTITIES = (
    "/info",
    "camera/image",
    "camera/recorded",
    "camera/lbpm/candidates",
    "camera/lbpm/chosen",
    "topdown/recorded",
    "topdown/lbpm/candidates",
    "topdown/lbpm/chosen",
    "metrics/lbpm/ade_m",
    "metrics/lbpm/fde_m",
    "metrics/lbpm/best_ade_m",
    "metrics/lbpm/distance_steps",
    "metrics/goal_steps",
)


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen")
    assert main(["data", "generate", "--out", str(out), *GENERATE, "--world-param", "size_m=30"]) == 0
    return out


@pytest.fixture(scope="module")
def imported(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bag")
    ts = get_typestore(Stores.ROS1_NOETIC)
    bag = write_bag(root / "drive.bag", 1, recording(ts, compressed=False, gnss_bad="status"), ts)
    out = root / "imported"
    topics = topics_file(root / "topics.toml")
    assert main(["data", "import-bag", str(bag), "--topics", str(topics), "--out", str(out)]) == 0
    return out


@pytest.fixture
def visualnav(tmp_path: Path) -> Path:
    visualnav_dir(tmp_path / "visualnav", "recon_traj_0", n=16)
    return tmp_path / "visualnav"


@pytest.fixture
def recon(tmp_path: Path) -> Path:
    write_recon(tmp_path / "recon" / "drive.hdf5", synthetic_record(*drive(16, 1.0, 0.3), width=64, height=48))
    return tmp_path / "recon" / "drive.hdf5"


def _listing(rrd: Path) -> str:
    rerun_cli = Path(sys.executable).with_name("rerun")
    if not rerun_cli.exists():
        pytest.skip("the rerun CLI (rerun-sdk's reader) is not beside this Python")
    done = subprocess.run([str(rerun_cli), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.parametrize("source", ["generated", "imported", "visualnav", "recon"])
def test_replay_writes_the_documented_entities(source: str, request, tmp_path: Path, capsys) -> None:
    data = request.getfixturevalue(source)
    out = tmp_path / "replay"
    code = main(["replay", str(data), "--models", "lbpm=pretrained:lbpm", "--out", str(out), "--max-frames", "10"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "replay.json").read_text())
    assert summary["frames"] == 10 and summary["selector"] == "heuristic"
    row = summary["models"]["lbpm"]
    assert np.isfinite(row["ade_m"]) and row["best_ade_m"] <= row["ade_m"] + 1e-9
    listing = _listing(out / "replay.rrd")
    root = summary["trajectories"][0].replace("#", "_").replace("/", "_")
    for entity in ENTITIES:
        assert (entity if entity.startswith("/") else f"/{root}/{entity}") in listing, entity
    sheet = cv2.imread(str(out / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 100 and sheet.std() > 5


def test_two_models_and_a_selector_side_by_side(generated: Path, tmp_path: Path) -> None:
    settings = ReplaySettings(selector="fusion", every=3, max_frames=5)
    models = {"lbpm": [Path("pretrained:lbpm")], "gnm": [Path("pretrained:gnm")]}
    summary = replay([generated], models, tmp_path / "o", settings)
    assert set(summary["models"]) == {"lbpm", "gnm"} and summary["frames"] == 5
    assert summary["models"]["gnm"]["ade_m"] != summary["models"]["lbpm"]["ade_m"]


def test_the_gbpm_view_places_the_paths_on_the_probability_map(generated: Path, tmp_path: Path, capsys) -> None:
    world = tmp_path / "world"
    assert main(["world", "render", "--seed", "5000", "--size", "30", "--out", str(world)]) == 0
    manifest = json.loads((generated / "manifest.json").read_text())
    assert manifest["worlds"][0]["seed"] == 5000  # the recording's own world, so its GNSS fixes lie on the map
    out = tmp_path / "replay"
    argv = ["replay", str(generated), "--models", "lbpm=pretrained:lbpm", "--out", str(out), "--max-frames", "4"]
    assert main([*argv, "--overhead", str(world / "overhead.png"), "--gbpm", "pretrained:gbpm"]) == 0, (
        capsys.readouterr()
    )
    listing = _listing(out / "replay.rrd")
    for entity in ("gbpm/map", "gbpm/recorded", "gbpm/lbpm/candidates", "gbpm/lbpm/chosen"):
        assert f"/{entity}" in listing, entity
    sidecar = json.loads((world / "overhead.json").read_text())
    (world / "overhead.json").write_text(json.dumps({**sidecar, "georef": None}))
    start = time.perf_counter()
    code, text = run_cli([*argv, "--overhead", str(world / "overhead.png"), "--gbpm", "pretrained:gbpm"], capsys)
    assert_refused(code, text, "no georeference", time.perf_counter() - start)


def test_path_errors_against_the_recorded_future() -> None:
    recorded = np.array([[0.25, 0.0], [0.5, 0.0], [0.75, 0.0]])
    candidates = np.stack([recorded + [0.0, 1.0], recorded])[:, :, :2]
    errors = path_errors(candidates, 0, recorded)
    assert errors == pytest.approx({"ade_m": 1.0, "fde_m": 1.0, "best_ade_m": 0.0})


def test_a_path_ahead_projects_below_the_horizon_and_one_behind_not_at_all() -> None:
    cam_to_robot = np.array([[0, 0, 1, 0.3], [-1, 0, 0, 0], [0, -1, 0, 0.5], [0, 0, 0, 1]], dtype=np.float64)
    camera = CameraModel(64, 48, 40.0, 40.0, 32.0, 24.0, cam_to_robot)
    ahead = image_strip(camera, np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    assert len(ahead) == 3 and np.allclose(ahead[:, 0], 32.0) and np.all(ahead[:, 1] > 24.0)
    assert np.all(np.diff(ahead[:, 1]) < 0)  # farther is higher in the image
    assert len(image_strip(camera, np.array([[-1.0, 0.0], [-2.0, 0.0]]))) == 0


def _refused(argv: list[str], expected: str, capsys) -> None:
    start = time.perf_counter()
    code, text = run_cli(argv, capsys)
    assert_refused(code, text, expected, time.perf_counter() - start)


def test_bad_inputs_are_one_line(generated: Path, tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "o")
    lbpm = ["--models", "lbpm=pretrained:lbpm"]
    _refused(["replay", str(tmp_path / "none"), *lbpm, "--out", out], "no such file or directory", capsys)
    _refused(["replay", str(generated), *lbpm, "--out", str(generated)], "inside the recording folder", capsys)
    _refused(["replay", str(generated), *lbpm, "--out", str(generated / "sub")], "inside the recording folder", capsys)
    _refused(["replay", str(generated), "--models", "x=pretrained:nosuch", "--out", out], "no such shipped", capsys)
    _refused(["replay", str(generated), "--models", "lbpm=pretrained:gnm", "--out", out], "not 'lbpm'", capsys)
    _refused(["replay", str(generated), *lbpm, "--out", out, "--selector", "nope"], "nope", capsys)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(pretrained_dir("pretrained:lbpm"), corrupt)
    weights = corrupt / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])
    _refused(["replay", str(generated), "--models", f"lbpm={corrupt}", "--out", out], str(corrupt), capsys)
    _refused(["replay", str(generated), *lbpm, "--out", out, "--gbpm", "pretrained:gbpm"], "go together", capsys)
    assert not (tmp_path / "o").exists()  # nothing written before the refusals
