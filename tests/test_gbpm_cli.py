"""`hybridnav gbpm predict`: outputs keep the georeference; bad input is one line, no traceback."""

import csv
import json

import cv2
import numpy as np
import pytest
import torch

from hybridnav.checkpoint import save_checkpoint
from hybridnav.cli.main import main
from hybridnav.data.raster_io import read_grid_json, write_raster_png
from hybridnav.models.gbpm import GBPM
from hybridnav.types import GeoReference, RasterMap


@pytest.fixture()
def checkpoint(tmp_path):
    torch.manual_seed(0)
    out = tmp_path / "ckpt"
    save_checkpoint(out, GBPM(base_width=4, depth=2), "gbpm", kind="network", trainer={"epoch": 1})
    return out


def _map(tmp_path, with_sidecar=True):
    rgb = (np.random.default_rng(0).random((37, 53, 3)) * 255).astype(np.uint8)
    png = tmp_path / "site.png"
    raster = RasterMap(rgb, 0.25, -6.0, 4.5, GeoReference(37.9, -122.3))
    write_raster_png(png, raster, {})
    if not with_sidecar:
        png.with_suffix(".json").unlink()
    return png


def test_predict_writes_png_npy_and_georef(tmp_path, checkpoint):
    png = _map(tmp_path)
    out = tmp_path / "out"
    rc = main(
        [
            "gbpm",
            "predict",
            str(png),
            "--out",
            str(out),
            "--checkpoint",
            str(checkpoint),
            "--tile",
            "32",
            "--overlap",
            "8",
            "--device",
            "cpu",
        ]
    )
    assert rc == 0
    prob = np.load(out / "site_gbpm.npy")
    assert prob.shape == (37, 53) and prob.dtype == np.float32 and 0 <= prob.min() and prob.max() <= 1
    img = cv2.imread(str(out / "site_gbpm.png"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (37, 53) and np.abs(img / 255.0 - prob).max() <= 0.5 / 255 + 1e-6
    meta, res, x0, y1, georef = read_grid_json(out / "site_gbpm.json")
    assert (res, x0, y1, georef) == (0.25, -6.0, 4.5, GeoReference(37.9, -122.3))
    assert meta["checkpoint"] == str(checkpoint)


def test_predict_with_explicit_grid_flags(tmp_path, checkpoint):
    png = _map(tmp_path, with_sidecar=False)
    out = tmp_path / "out"
    assert (
        main(
            [
                "gbpm",
                "predict",
                str(png),
                "--out",
                str(out),
                "--checkpoint",
                str(checkpoint),
                "--tile",
                "32",
                "--overlap",
                "8",
                "--resolution",
                "0.5",
                "--x-min",
                "10",
                "--y-max",
                "20",
            ]
        )
        == 0
    )
    meta = json.loads((out / "site_gbpm.json").read_text())
    assert (meta["resolution"], meta["x_min"], meta["y_max"], meta["georef"]) == (0.5, 10.0, 20.0, None)


@pytest.mark.parametrize(
    "case, message",
    [
        ("garbage", "not a readable image"),
        ("one-pixel", "1×1 px; an overhead map needs sides of at least 16 px"),
        ("grey", "a greyscale image; overhead maps are RGB"),
        ("16-bit", "a uint16 image; overhead maps are 8-bit RGB"),
        ("no-georef", "no georeference"),
        ("half-flags", "go together"),
        ("no-checkpoint", "no such directory"),
        ("bad-tile", "key 'tile'"),
    ],
)
def test_predict_errors_are_one_line(tmp_path, checkpoint, capsys, case, message):
    png = _map(tmp_path, with_sidecar=case != "no-georef")
    if case == "garbage":
        png.write_bytes(b"\x89PNG truncated")
    elif case == "one-pixel":
        cv2.imwrite(str(png), np.zeros((1, 1, 3), np.uint8))
    elif case == "grey":
        cv2.imwrite(str(png), np.zeros((64, 64), np.uint8))
    elif case == "16-bit":
        cv2.imwrite(str(png), np.zeros((64, 64, 3), np.uint16))
    args = [
        "gbpm",
        "predict",
        str(png),
        "--out",
        str(tmp_path / "out"),
        "--checkpoint",
        str(tmp_path / "nope" if case == "no-checkpoint" else checkpoint),
        "--tile",
        "30" if case == "bad-tile" else "32",
        "--overlap",
        "8",
    ]
    if case == "half-flags":
        args += ["--resolution", "0.5"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def _gbpm_with_spread(path, spread):
    history = [{"epoch": 1, "val_auroc": 0.6, "val_spread": spread}]
    save_checkpoint(path, GBPM(base_width=4, depth=2), "gbpm", kind="network", trainer={"epoch": 1, "history": history})
    return path


@pytest.mark.parametrize(("spread", "warns"), [(0.012, True), (0.09, False)])
def test_validate_warns_on_a_near_constant_gbpm(tmp_path, capsys, spread, warns):
    ckpt = _gbpm_with_spread(tmp_path / "gbpm", spread)
    exp = tmp_path / "exp.toml"
    exp.write_text(
        f"""
[experiment]
name = "t"
seeds = 1
[world]
name = "mujoco-outdoor"
size_m = 40
[[agents]]
name = "map + DWA"
local_model = "dwa"
global_model = {{ name = "gbpm", checkpoint = "{ckpt}" }}
global_planner = "grid-astar"
selector = "corridor"
tracker = "mpc"
[[scenarios]]
name = "easy"
"""
    )
    assert main(["eval", "validate", str(exp)]) == 0
    out = capsys.readouterr().out
    assert ("warning: map + DWA global_model.checkpoint" in out and "val_spread 0.012, below 0.03" in out) == warns


def test_eval_map_scores_models_beside_the_truth_and_a_constant(tmp_path, capsys):
    ckpt = _gbpm_with_spread(tmp_path / "gbpm", 0.09)
    out = tmp_path / "map"
    argv = ["eval", "map", "--models", f"mine={ckpt}", "constant", "--out", str(out), "--worlds", "1"]
    assert main([*argv, "--world-seed", "5", "--size-m", "40", "--pairs", "4"]) == 0
    rows = {r["model"]: r for r in csv.DictReader((out / "map_quality.csv").open())}
    assert set(rows) == {"constant 0.5 (reference)", "mine", "constant", "ground-truth"}
    assert (
        float(rows["ground-truth"]["auroc"]) == 1.0 and float(rows["ground-truth"]["routes_untraversable_share"]) == 0
    )
    assert float(rows["constant"]["auroc"]) == 0.5 and float(rows["constant"]["spread_std"]) == 0.0
    assert float(rows["mine"]["deep_mud_cells"]) >= 0 and (out / "pictures" / "world000005.png").is_file()
    md = (out / "map_quality.md").read_text()
    assert "| ground-truth | 1.000 [1.000–1.000] |" in md and f"mine: {ckpt}" in md


@pytest.mark.parametrize(
    ("models", "message"),
    [
        (["gbpm="], "--models 'gbpm=': write LABEL=CHECKPOINT"),
        (["a=x", "a=y"], "--models: labels repeat"),
        (["nosuch"], "nosuch"),
    ],
)
def test_eval_map_bad_models_are_one_line(tmp_path, capsys, models, message):
    assert main(["eval", "map", "--models", *models, "--out", str(tmp_path / "m"), "--worlds", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err and not (tmp_path / "m").exists()
