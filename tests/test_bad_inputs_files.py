"""More bad inputs, in the same table form as test_bad_inputs.py: checkpoints converted or edited by hand, result
stores and folders that are not what they claim, numbers that are not finite. Each is refused in one line, exit 2,
nothing written, under 10 s."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest
from test_bad_inputs import (
    _replace_weights,
    assert_refused,
    checkpoints,
    experiment,
    files_under,
    run_cli,
)

__all__ = ["checkpoints"]  # the module-scoped fixture, shared with test_bad_inputs.py


def _set_meta(ckpt: Path, **keys: object) -> None:
    """Set or remove (value None) top-level keys of config.json, as a hand edit would."""
    path = next(ckpt.glob("*/config.json"))
    meta = json.loads(path.read_text())
    for key, value in keys.items():
        if value is None:
            meta.pop(key, None)
        else:
            meta[key] = value
    path.write_text(json.dumps(meta))


def _cast_weights(ckpt: Path, dtype: str) -> bytes:
    """The checkpoint's own tensors with every float one cast to `dtype`, as a careless conversion would."""
    import torch
    from safetensors.torch import load_file, save

    state = load_file(str(next(ckpt.glob("*/model.safetensors"))))
    return save({k: v.to(getattr(torch, dtype)) if v.is_floating_point() else v for k, v in state.items()})


def _float64_under_float16(ckpt: Path) -> None:
    _replace_weights(ckpt, _cast_weights(ckpt, "float64"))
    _set_meta(ckpt, weights_dtype="float16")


# (id, model, how the checkpoint is spoiled, what the one line must say)
DTYPE_CASES = [
    ("int8-weights", "lbpm", lambda c: _replace_weights(c, _cast_weights(c, "int8")), "is int8, but"),
    ("float64-under-float16", "viking", _float64_under_float16, "is float64, but"),
    ("weights-dtype-edited", "lbpm", lambda c: _set_meta(c, weights_dtype="float16"), "[weights_dtype] says float16"),
    ("weights-dtype-unknown", "lbpm", lambda c: _set_meta(c, weights_dtype="int4"), "key 'weights_dtype' is 'int4'"),
]


@pytest.mark.parametrize("model, spoil, expected", [c[1:] for c in DTYPE_CASES], ids=[c[0] for c in DTYPE_CASES])
def test_a_converted_or_edited_checkpoint_is_refused(
    tmp_path: Path, checkpoints: Path, capsys, model: str, spoil, expected: str
) -> None:
    shutil.copytree(checkpoints / model, tmp_path / "ck")
    spoil(tmp_path / "ck")
    path = experiment(tmp_path, local=f'{{ name = "{model}", checkpoint = "ck" }}')
    before = files_under(tmp_path)
    start = time.perf_counter()
    code, text = run_cli(["eval", "validate", str(path)], capsys)
    assert_refused(code, text, expected, time.perf_counter() - start)
    assert files_under(tmp_path) == before


def test_a_float16_checkpoint_that_says_so_loads(tmp_path: Path, checkpoints: Path, capsys) -> None:
    """The shipped form: fp16 tensors under weights_dtype = "float16" (the check must not refuse it)."""
    shutil.copytree(checkpoints / "lbpm", tmp_path / "ck")
    _replace_weights(tmp_path / "ck", _cast_weights(tmp_path / "ck", "float16"))
    _set_meta(tmp_path / "ck", weights_dtype="float16")
    code, text = run_cli(
        ["eval", "validate", str(experiment(tmp_path, local='{ name = "lbpm", checkpoint = "ck" }'))], capsys
    )
    assert code == 0, text


def test_an_exported_checkpoint_without_trained_with_warns_that_staleness_is_unknown(
    tmp_path: Path, checkpoints: Path, capsys
) -> None:
    from hybridnav import checkpoint

    shutil.copytree(checkpoints / "viking", tmp_path / "ck")
    _set_meta(tmp_path / "ck", weights_dtype="float32", trained_with=None)  # exported, then edited by hand
    checkpoint.load_model(tmp_path / "ck")
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has no key 'trained_with'" in err and "may have changed" in err, err


def _png_header(path: Path, width: int, height: int) -> Path:
    """A PNG whose header claims width × height: enough for any reader to know its size, nothing to decode."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)))
    return path


def _topics(path: Path, camera_to_robot: list[float]) -> Path:
    from test_import_bag import TOPICS

    lines = [f'{k} = "{v}"' for k, v in TOPICS.items()] + [f"camera_to_robot = {camera_to_robot}"]
    path.write_text("\n".join(lines) + "\n")
    return path


RECON_CAMERA = [0, 0, 1, 0.3, -1, 0, 0, 0, 0, -1, 0, 0.5, 0, 0, 0, 1]


def _plugin(folder: Path, name: str, body: str) -> str:
    path = folder / name
    path.write_text(body)
    return str(path)


def _experiment_in(folder: Path, **parts: str) -> str:
    folder.mkdir()
    return str(experiment(folder, **parts))


def file_cases(tmp: Path) -> list[tuple[list[str], str]]:
    """(argv, what the one line must say) for inputs that are files or folders of the wrong kind."""
    (tmp / "store").mkdir()
    (tmp / "store" / "results.sqlite").write_bytes(b"")
    (tmp / "bag2").mkdir()
    (tmp / "bag2" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (tmp / "empty").mkdir()
    (tmp / "notes").mkdir()
    (tmp / "notes" / "readme.txt").write_text("not a bag")
    (tmp / "data").mkdir()
    good = str(_topics(tmp / "good.toml", RECON_CAMERA))
    scaled = str(_topics(tmp / "scaled.toml", [2 * v if i < 12 else v for i, v in enumerate(RECON_CAMERA)]))
    zeros = str(_topics(tmp / "zeros.toml", [0] * 15 + [1]))
    exp = str(experiment(tmp))
    mpc = _plugin(
        tmp,
        "mpc_again.py",
        "from hybridnav.registry import register\n\n@register('tracker', 'mpc')\nclass T:\n    pass\n",
    )
    leaves = _plugin(tmp, "leaves.py", "raise SystemExit(0)\n")
    broken = _plugin(tmp, "broken.py", "def oops(:\n")
    imp = ["data", "import-bag"]
    looped = _experiment_in(tmp / "e1", local='{ name = "lbpm", checkpoint = "loop-a" }')
    (tmp / "e1" / "loop-a").symlink_to(tmp / "e1" / "loop-b")
    (tmp / "e1" / "loop-b").symlink_to(tmp / "e1" / "loop-a")
    predict = ["gbpm", "predict", "--out", str(tmp / "p"), "--checkpoint", str(tmp / "nope")]
    return [
        (["eval", "run", exp, "--out", str(tmp / "store"), "--workers", "0"], "the result store is empty (0 bytes)"),
        ([*imp, str(tmp / "bag2"), "--topics", scaled, "--out", str(tmp / "o")], "not orthonormal"),
        ([*imp, str(tmp / "bag2"), "--topics", zeros, "--out", str(tmp / "o")], "not orthonormal"),
        ([*imp, str(tmp / "bag2"), "--topics", good, "--out", str(tmp / "bag2")], "is the input folder"),
        ([*imp, str(tmp / "bag2"), "--topics", good, "--out", str(tmp / "bag2" / "x")], "lies inside the input"),
        ([*imp, str(tmp / "empty"), "--topics", good, "--out", str(tmp / "o")], "a folder without metadata.yaml"),
        ([*imp, str(tmp / "notes"), "--topics", good, "--out", str(tmp / "o")], "a folder without metadata.yaml"),
        (
            [*imp, str(tmp / "bag2"), "--topics", str(tmp / "missing.toml"), "--out", str(tmp / "o")],
            ".toml topics file",
        ),
        (
            ["eval", "offline", "--data", str(tmp / "data"), "--models", "gnm=x", "--out", str(tmp / "data")],
            "is the input",
        ),
        ([*predict, str(tmp / "m.png"), "--resolution", "1", "--x-min", "inf", "--y-max", "0"], "must be finite"),
        ([*predict, str(_png_header(tmp / "huge.png", 20000, 20000))], "px by its header"),
        ([*predict, str(_png_header(tmp / "big.png", 9000, 9000))], "9000×9000 px"),
        (["eval", "validate", looped], "loop-a: cannot resolve the path (Symlink loop"),
        (["eval", "validate", _experiment_in(tmp / "e2", experiment=f'plugins = ["{mpc}"]')], "already the tracker"),
        (["eval", "validate", _experiment_in(tmp / "e3", experiment=f'plugins = ["{leaves}"]')], "SystemExit"),
        (["eval", "validate", _experiment_in(tmp / "e4", experiment=f'plugins = ["{broken}"]')], "SyntaxError"),
    ]


def _entries(folder: Path) -> dict[str, float]:
    """files_under, without following links (the case list holds a symlink loop); a folder counts by its name,
    since a lock file taken and given back touches its time."""
    return {str(p.relative_to(folder)): 0.0 if p.is_dir() else p.lstat().st_mtime for p in folder.rglob("*")}


def test_files_and_folders_of_the_wrong_kind_are_one_line(tmp_path: Path, capsys) -> None:
    for argv, expected in file_cases(tmp_path):
        before = _entries(tmp_path)
        start = time.perf_counter()
        code, text = run_cli(argv, capsys)
        assert_refused(code, text, expected, time.perf_counter() - start)
        assert _entries(tmp_path) == before, argv
    assert (tmp_path / "store" / "results.sqlite").stat().st_size == 0


def test_more_workers_than_cores_run_as_many_as_cores_with_a_note(capsys) -> None:
    import os

    from hybridnav.workers import local_workers

    cores = len(os.sched_getaffinity(0))
    assert local_workers(cores) == cores and capsys.readouterr().err == ""
    assert local_workers(1000) == cores
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--workers 1000: this machine has {cores} CPU core(s)" in err


def test_data_inspect_flags_a_camera_pose_that_is_not_rigid(tmp_path: Path) -> None:
    import dataclasses

    import numpy as np

    from hybridnav.data.recon import write_recon
    from hybridnav.data.summary import summarize
    from hybridnav.data.synthetic import drive, synthetic_record

    pos, yaw = drive(20, 1.0, 0.1)
    rec = synthetic_record(pos, yaw, width=128, height=96, with_depth=False)
    scaled = np.asarray(rec.camera.cam_to_robot) * np.diag([2.0, 2.0, 2.0, 1.0]).sum(axis=0)
    write_recon(
        tmp_path / "r.hdf5", dataclasses.replace(rec, camera=dataclasses.replace(rec.camera, cam_to_robot=scaled))
    )
    problems = summarize(tmp_path).problems
    assert any("r.hdf5" in p and "not a rigid transform" in p for p in problems), problems
    write_recon(tmp_path / "r.hdf5", rec)
    assert not any("rigid" in p for p in summarize(tmp_path).problems)


def _two_recordings(folder: Path) -> Path:
    """Two synthetic recordings: a train and a test side, and nothing left for validation."""
    from hybridnav.data.recon import write_recon
    from hybridnav.data.synthetic import drive, synthetic_record

    folder.mkdir()
    for k in range(2):
        pos, yaw = drive(30, 1.0, 0.1, start=(3.0 * k, 0.0, 0.0))
        write_recon(folder / f"run{k}.hdf5", synthetic_record(pos, yaw, width=128, height=96, seed=k))
    return folder


def late_cases(tmp: Path) -> list[tuple[list[str], str]]:
    """(argv, what the one line must say) for refusals that once came after work or a written file."""
    data = str(_two_recordings(tmp / "data"))
    train = ["train", "gnm", "--profile", "tiny", "--data", data, "--out", str(tmp / "t")]
    generate = ["data", "generate", "--out", str(tmp / "g"), "--worlds", "1", "--steps", "2"]
    short = str(experiment(tmp, experiment="episode_timeout_s = 0.001"))
    return [
        (train, "no validation recordings, so no epoch can be chosen"),
        ([*train, "--device", "cuda"], "no CUDA GPU on this machine"),
        (["train", "dwa", "--data", data, "--out", str(tmp / "t")], "is a planner without loss"),
        ([*generate, "--world-param", "size_m=abc"], "key 'size_m' must be float, got str 'abc'"),
        ([*generate, "--world-param", "sizem=30"], "unknown key 'sizem'"),
        ([*generate, "--seed", "-1"], "--seed: must be ≥ 0, got -1"),
        (["reproduce", "--plan", "quick", "--out", str(tmp / "r"), "--seed", "-1"], "--seed -1: must be ≥ 0"),
        (["reproduce", "--plan", "quick", "--out", str(tmp / "r"), "--device", "tpu"], "is not a torch device"),
        (["eval", "validate", short], "key 'episode_timeout_s' is 0.001 s, too short"),
        (["bench", "planners", "--out", str(tmp / "b"), "--min-distance", "1000"], "its diagonal is 283 m"),
    ]


def test_refusals_come_before_any_work_or_file(tmp_path: Path, capsys) -> None:
    for argv, expected in late_cases(tmp_path):
        before = _entries(tmp_path)
        start = time.perf_counter()
        code, text = run_cli(argv, capsys)
        assert_refused(code, text, expected, time.perf_counter() - start)
        assert "training" not in text, text  # nothing announced as started
        assert _entries(tmp_path) == before, argv
    assert not (tmp_path / "data" / "split.json").exists()


def _edit_tensors(ckpt: Path, add: bool) -> bytes:
    """The checkpoint's tensors with one added or one removed, as a mismatched hand edit would leave them."""
    import torch
    from safetensors.torch import load_file, save

    state = load_file(str(next(ckpt.glob("*/model.safetensors"))))
    if add:
        state["extra.weight"] = torch.zeros(3)
    else:
        state.pop(sorted(state)[0])
    return save(state)


@pytest.mark.parametrize(
    "add, expected", [(True, "1 unexpected, first 'extra.weight'"), (False, "1 tensor(s) missing")]
)
def test_a_tensor_added_or_removed_is_named_in_a_short_line(
    tmp_path: Path, checkpoints: Path, capsys, add: bool, expected: str
) -> None:
    shutil.copytree(checkpoints / "lbpm", tmp_path / "ck")
    _replace_weights(tmp_path / "ck", _edit_tensors(tmp_path / "ck", add))
    path = experiment(tmp_path, local='{ name = "lbpm", checkpoint = "ck" }')
    start = time.perf_counter()
    code, text = run_cli(["eval", "validate", str(path)], capsys)
    assert_refused(code, text, expected, time.perf_counter() - start)
    assert len(text.replace(str(tmp_path), "")) < 350, text  # torch's own message, with the config, was 1.1 KB


def test_weights_are_written_with_the_mode_of_every_other_file(tmp_path: Path) -> None:
    from hybridnav.checkpoint import save_checkpoint
    from hybridnav.models.gbpm import GBPM
    from hybridnav.train.profiles import PROFILES

    ckpt = save_checkpoint(tmp_path / "g", GBPM(**PROFILES["tiny"].model_kwargs("gbpm")), "gbpm", "network")
    assert (ckpt / "model.safetensors").stat().st_mode == (ckpt / "config.json").stat().st_mode


def test_a_folder_that_takes_no_files_is_not_called_missing(capsys) -> None:
    if not Path("/proc/self").is_dir():
        pytest.skip("no /proc here")
    code, text = run_cli(["world", "render", "--out", "/proc/x"], capsys)
    assert_refused(code, text, "/proc takes no new files", 0)
    assert "/proc: No such file" not in text


def test_table_i_refuses_recordings_from_a_shipped_models_training_worlds(tmp_path: Path, capsys) -> None:
    """`data generate`'s default seed 0 gives world seeds 0, 1, ...: the shipped models' own training worlds."""
    from hybridnav.data.recon import write_recon
    from hybridnav.data.synthetic import drive, synthetic_record

    (tmp_path / "d").mkdir()
    for k in range(2):
        pos, yaw = drive(40, 1.0, 0.1, start=(3.0 * k, 0.0, 0.0))
        write_recon(tmp_path / "d" / f"world00000{k}_traj000.hdf5", synthetic_record(pos, yaw, seed=k))
    argv = ["eval", "offline", "--data", str(tmp_path / "d"), "--models", "gnm=pretrained:gnm"]
    before = _entries(tmp_path)
    start = time.perf_counter()
    code, text = run_cli([*argv, "--out", str(tmp_path / "t"), "--every-recording"], capsys)
    assert_refused(code, text, "2 recording(s) of every recording come from worlds it was trained or chosen", 0)
    assert time.perf_counter() - start < 10 and _entries(tmp_path) == before


def test_a_plugin_class_without_a_docstring_is_not_described_by_its_base() -> None:
    from torch import nn

    from hybridnav.eval.closed_loop.schema_doc import _summary

    class Bare(nn.Module):
        pass

    assert "Base class" not in _summary(Bare)


def test_the_top_level_help_lists_an_installed_plugins_model_for_train(tmp_path: Path) -> None:
    from test_bad_inputs import subprocess_cli

    info = tmp_path / "siamese_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: siamese-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[hybridnav.local_models]\nsiamese-wta = siamese_mod:Siamese\n")
    env = {"PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    code, text, _ = subprocess_cli(["--help"], tmp_path, env)
    assert code == 0 and "siamese-wta" in " ".join(text.split()), text


def test_data_inspect_shows_the_split(tmp_path: Path, capsys) -> None:
    from hybridnav.data.split import load_or_create_split

    _two_recordings(tmp_path / "d")
    code, text = run_cli(["data", "inspect", str(tmp_path / "d")], capsys)
    assert "split        none yet" in text and "three worlds" in text
    load_or_create_split(tmp_path / "d", ["run0", "run1"])
    code, text = run_cli(["data", "inspect", str(tmp_path / "d")], capsys)
    assert "split        1 train / 0 val / 1 test recordings" in text, text
