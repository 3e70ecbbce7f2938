"""A table of bad inputs, each refused before any work in one line: exit 2, one `hybridnav: error:`, no traceback,
nothing written, in under 10 s.

Most cases run the CLI in this process (a subprocess per case would cost a torch import each); the few that
need a process of their own (a broken plugin on the path, a seed count that once grew to 2.5 GB) run one.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybridnav.cli.main import main
from hybridnav.errors import HybridnavError
from hybridnav.registry import create

BASE = """
[experiment]
{experiment}

[world]
name = "mujoco-outdoor"
{world}

[[agents]]
name = "a"
local_model = {local}
selector = {selector}
tracker = {tracker}
{agent}

[[scenarios]]
name = "easy"
difficulty = "easy"
{scenario}
"""
DEFAULTS = {
    "experiment": "seeds = 2",
    "world": "size_m = 60",
    "local": '"arc-fan"',
    "selector": '"fusion"',
    "tracker": '"mpc"',
    "agent": "",
    "scenario": "",
}


def experiment(tmp: Path, **parts: str) -> Path:
    path = tmp / "exp.toml"
    path.write_text(BASE.format(**{**DEFAULTS, **parts}))
    return path


def files_under(folder: Path) -> dict[str, float]:
    return {str(p.relative_to(folder)): p.stat().st_mtime for p in folder.rglob("*")}


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's refusals exit from inside parse_args
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out + out.err


def assert_refused(code: int, text: str, expected: str, seconds: float) -> None:
    errors = [line for line in text.splitlines() if line.startswith("hybridnav: error:")]
    assert code == 2, text
    assert len(errors) == 1, text
    assert "Traceback" not in text, text
    assert expected in errors[0], errors[0]
    assert seconds < 10, f"took {seconds:.1f} s"


# (id, experiment-file parts, what the one line must say)
EXPERIMENT_CASES = [
    ("seeds-1e9", {"experiment": "seeds = 1000000000"}, "key 'seeds' must be in [1, 100000] (per experiment"),
    ("seeds-0", {"experiment": "seeds = 0"}, "key 'seeds' must be in [1, 100000]"),
    ("worlds-0", {"experiment": "worlds = 0"}, "key 'worlds' must be in [1, 10000]"),
    ("worlds-1e6", {"experiment": "worlds = 1000000"}, "key 'worlds' must be in [1, 10000]"),
    ("timeout-negative", {"experiment": "episode_timeout_s = -1"}, "key 'episode_timeout_s' must be ≥ 0"),
    ("size-0", {"world": "size_m = 0"}, "[world]: key 'size_m' must be in [20, 1000]"),
    ("size-negative", {"world": "size_m = -60"}, "[world]: key 'size_m' must be in [20, 1000]"),
    ("size-1e9", {"world": "size_m = 1e9"}, "[world]: key 'size_m' must be in [20, 1000] (building"),
    ("image-width-0", {"world": "image_width = 0"}, "key 'image_width' must be in [8, 2048]"),
    ("gnss-noise-negative", {"world": "gnss_noise_m = -1.0"}, "key 'gnss_noise_m' must be in [0, 100]"),
    ("world-inf", {"world": "gnss_noise_m = inf"}, "numbers must be finite"),
    (
        "scenario-world-override",
        {"scenario": "world = { gnss_noise_m = -1.0 }"},
        "scenarios[0].world: key 'gnss_noise_m'",
    ),
    ("mpc-horizon-0", {"tracker": '{ name = "mpc", horizon = 0 }'}, "agents[0].tracker: key 'horizon' must be in [2"),
    ("fusion-k-negative", {"selector": '{ name = "fusion", k = -3.0 }'}, "key 'k' must be in [0, 1], got -3.0"),
    ("fusion-k-above-1", {"selector": '{ name = "fusion", k = 1.5 }'}, "key 'k' must be in [0, 1], got 1.5"),
    ("arc-horizon-0", {"local": '{ name = "arc-fan", horizon = 0 }'}, "key 'horizon' must be in [1, 100]"),
    ("candidates-0", {"agent": "num_candidates = 0"}, "key 'num_candidates' must be in [1, 1024]"),
    ("p-lethal-2", {"agent": "p_lethal = 2.0"}, "key 'p_lethal' must be in [0, 1]"),
    ("time-limit-0", {"scenario": "time_limit_s = 0"}, "key 'time_limit_s' must be in (0, 3600]"),
    ("canopy-share", {"scenario": "canopy_target = 1.5"}, "key 'canopy_target' must be in [0, 1]"),
    ("time-limit-kind", {"scenario": 'time_limit = "route-ish"'}, "key 'time_limit' must be one of fixed, route"),
    (
        "time-limit-floor",
        {"scenario": 'time_limit = "route"\ntime_limit_floor_s = 500'},
        "key 'time_limit_floor_s' (500) exceeds 'time_limit_s' (60.0)",
    ),
    ("lbpm-no-checkpoint", {"local": '"lbpm"'}, "'lbpm' is a learned model with no checkpoint"),
    ("gnm-no-checkpoint", {"local": '{ name = "gnm", context_size = 2 }'}, "random_init = true to mean it"),
    ("seed-list-negative", {"experiment": "seeds = [3, -1]"}, "each ≥ 0"),
    (
        "topological-without-traversal",
        {"local": '{ name = "gnm", context_size = 2 }', "agent": "random_init = true\ntopological_map = true"},
        "agents[0] 'a' has topological_map = true but scenario 'easy' has no traversal to follow; set traversal = true",
    ),
    (
        "topological-model-without-images",
        {"agent": "topological_map = true", "scenario": "traversal = true"},
        "needs a local_model that takes a goal image, and 'arc-fan' reads no images",
    ),
    (
        "topological-and-goal-image",
        {
            "local": '{ name = "gnm", context_size = 2 }',
            "agent": "random_init = true\ntopological_map = true\ngoal_image = true",
            "scenario": "traversal = true",
        },
        "keys 'topological_map' and 'goal_image' exclude each other",
    ),
    ("topomap-key-alone", {"agent": "topomap_radius = 2"}, "key 'topomap_radius' applies only with topological_map"),
    (
        "topomap-radius-range",
        {"agent": "topological_map = true\ntopomap_radius = -1", "scenario": "traversal = true"},
        "key 'topomap_radius' must be in [0, 100]",
    ),
    (
        "experiment-prefix-once",
        {"experiment": "seeds = [1, 1]"},
        "exp.toml: [experiment]: key 'seeds' must be a non-empty list of distinct ints",
    ),
]


@pytest.mark.parametrize("parts, expected", [c[1:] for c in EXPERIMENT_CASES], ids=[c[0] for c in EXPERIMENT_CASES])
def test_experiment_file_is_refused_at_validate(tmp_path: Path, capsys, parts: dict, expected: str) -> None:
    path = experiment(tmp_path, **parts)
    before = files_under(tmp_path)
    start = time.perf_counter()
    code, text = run_cli(["eval", "validate", str(path)], capsys)
    assert_refused(code, text, expected, time.perf_counter() - start)
    assert text.count("[experiment]") <= 1, text
    assert files_under(tmp_path) == before


def test_the_base_file_and_a_deliberately_untrained_model_are_valid(tmp_path: Path, capsys) -> None:
    assert run_cli(["eval", "validate", str(experiment(tmp_path))], capsys)[0] == 0
    untrained = experiment(tmp_path, local='{ name = "gnm", context_size = 2 }', agent="random_init = true")
    code, text = run_cli(["eval", "validate", str(untrained)], capsys)
    assert code == 0 and "valid" in text
    topological = experiment(
        tmp_path,
        local='{ name = "gnm", context_size = 2 }',
        agent="random_init = true\ntopological_map = true\ntopomap_radius = 2",
        scenario="traversal = true\ntraversal_dt_s = 0.5",
    )
    code, text = run_cli(["eval", "validate", str(topological)], capsys)
    assert code == 0 and "valid" in text


def test_direct_construction_refuses_what_the_file_refuses() -> None:
    """One range per key: the constructor, the registry and the experiment file say the same thing."""
    from hybridnav.control.mpc import MPCTracker
    from hybridnav.nav.selectors.fusion import FusionSelector
    from hybridnav.sim.world import MujocoOutdoorWorld

    for build, key in (
        (lambda: MujocoOutdoorWorld(size_m=0.0), "size_m"),
        (lambda: MujocoOutdoorWorld(image_width=0), "image_width"),
        (lambda: MPCTracker(horizon=0), "horizon"),
        (lambda: FusionSelector(k=-3.0), "k"),
        (lambda: create("tracker", "mpc", horizon=0), "horizon"),
    ):
        with pytest.raises(HybridnavError, match=rf"key '{key}' must be in \[") as err:
            build()
        assert "\n" not in str(err.value)


def test_a_directory_given_as_the_config_file_is_named_as_one(tmp_path: Path, capsys) -> None:
    code, text = run_cli(["eval", "validate", str(tmp_path)], capsys)
    assert_refused(code, text, "is a directory, not a config file; pass the .toml experiment file", 0)


@pytest.fixture
def blocker(tmp_path: Path) -> Path:
    """A file where an output folder should go."""
    path = tmp_path / "in-the-way"
    path.write_text("not a folder")
    return path


def cli_cases(tmp: Path, blocker: Path) -> list[tuple[list[str], str]]:
    exp = str(experiment(tmp))
    under = str(blocker / "sub")
    in_way = "a file is in the way of the output folder"
    return [
        (["eval", "run", exp, "--out", str(blocker), "--workers", "0"], in_way),
        (["eval", "run", exp, "--out", under, "--workers", "0"], f"{blocker} is a file"),
        (["eval", "run", exp, "--out", str(tmp / "o"), "--workers", "-1"], "--workers: must be ≥ 0, got -1"),
        (["eval", "report", str(tmp), "--out", str(blocker)], in_way),
        (["eval", "offline", "--data", str(tmp), "--models", "gnm=x", "--out", str(blocker)], in_way),
        (["data", "generate", "--out", str(blocker), "--worlds", "1", "--steps", "1"], in_way),
        (["data", "generate", "--out", str(tmp / "d"), "--worlds", "0", "--steps", "1"], "--worlds: must be ≥ 1"),
        (["bench", "planners", "--out", under], f"{blocker} is a file"),
        (["reproduce", "--out", str(blocker)], in_way),
        (["reproduce", "--out", str(tmp / "r"), "--workers", "-2"], "--workers: must be ≥ 0"),
        (["train", "gnm", "--profile", "tiny", "--data", str(tmp), "--out", str(blocker)], in_way),
        (
            ["train", "gnm", "--profile", "tiny", "--data", str(tmp), "--out", str(tmp / "t"), "--epochs", "0"],
            "--epochs",
        ),
        (
            ["train", "gnm", "--profile", "tiny", "--data", str(tmp), "--out", str(tmp / "t"), "--batch-size", "0"],
            "must be ≥ 1",
        ),
        (
            ["train", "gnm", "--profile", "tiny", "--data", str(tmp), "--out", str(tmp / "t"), "--lr", "-1"],
            "--lr: must be > 0",
        ),
        (["world", "render", "--out", str(blocker)], in_way),
        (["bench", "planners", "--out", str(tmp / "b"), "--time-budgets", "1,,2"], "'1,,2': an entry is empty"),
        (
            ["eval", "offline", "--data", str(tmp / "recordings"), "--models", "lbpm", "--out", str(tmp / "t1")],
            "--models 'lbpm': no such checkpoint folder; write NAME=CHECKPOINT_DIR",
        ),
        (
            ["data", "generate", "--out", str(tmp / "d"), "--worlds", "1", "--steps", "2"]
            + ["--explore-param", "goal_min=10", "--explore-param", "goal_max=2"],
            "goal_min=10, goal_max=2: need 0 < goal_min ≤ goal_max",
        ),
    ]


def test_cli_numbers_and_output_folders_are_checked_first(tmp_path: Path, blocker: Path, capsys) -> None:
    for argv, expected in cli_cases(tmp_path, blocker):
        before = files_under(tmp_path)
        start = time.perf_counter()
        code, text = run_cli(argv, capsys)
        assert_refused(code, text, expected, time.perf_counter() - start)
        assert files_under(tmp_path) == before, argv


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through permission bits; the file cases cover the check")
def test_an_unwritable_output_folder_is_named_as_such(tmp_path: Path, capsys) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, text = run_cli(["eval", "run", str(experiment(tmp_path)), "--out", str(locked / "o")], capsys)
        assert_refused(code, text, "output folder is not writable", 0)
    finally:
        locked.chmod(0o700)


def subprocess_cli(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> tuple[int, str, float]:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "hybridnav.cli.main", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **(env or {})},
    )
    return done.returncode, done.stdout + done.stderr, time.perf_counter() - start


def test_a_huge_seed_count_is_refused_before_any_list_is_built(tmp_path: Path) -> None:
    path = experiment(tmp_path, experiment="seeds = 1000000000")
    code, text, seconds = subprocess_cli(["eval", "run", str(path), "--out", str(tmp_path / "o")], tmp_path)
    assert_refused(code, text, "a larger sweep would not finish; split it", seconds)
    assert not (tmp_path / "o").exists()


def broken_plugin(folder: Path, target: str) -> dict[str, str]:
    """An installed distribution (a dist-info on PYTHONPATH) whose tracker entry point does not load."""
    info = folder / "broken_plugin-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[hybridnav.trackers]\nbroken = {target}\n")
    (folder / "broken_plugin_mod.py").write_text("raise RuntimeError('the plugin is half written')\n")
    (folder / "empty_plugin_mod.py").write_text("")
    return {"PYTHONPATH": os.pathsep.join([str(folder), os.environ.get("PYTHONPATH", "")])}


@pytest.mark.parametrize(
    "target, cause",
    [
        ("broken_plugin_mod:Tracker", "RuntimeError: the plugin is half written"),
        ("empty_plugin_mod:Tracker", "AttributeError"),
    ],
)
def test_a_plugin_that_does_not_load_is_one_line_naming_it(tmp_path: Path, target: str, cause: str) -> None:
    env = broken_plugin(tmp_path / "site", target)
    path = experiment(tmp_path, tracker='"broken"')
    code, text, seconds = subprocess_cli(["eval", "validate", str(path)], tmp_path, env)
    assert_refused(code, text, "entry point 'broken' in group hybridnav.trackers", seconds)
    assert "package broken-plugin 0.1" in text and cause in text


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Small, untrained but complete checkpoints of lbpm, viking and the gbpm network (quick-profile sizes)."""
    from hybridnav.checkpoint import save_checkpoint
    from hybridnav.models.gbpm import GBPM
    from hybridnav.train.profiles import PROFILES

    folder = tmp_path_factory.mktemp("checkpoints")
    quick = PROFILES["quick"]
    for name in ("lbpm", "viking"):
        save_checkpoint(folder / name, create("local_model", name, **quick.model_kwargs(name)), name)
    save_checkpoint(folder / "gbpm", GBPM(**quick.model_kwargs("gbpm")), "gbpm", "network")
    return folder


def _edit_config(ckpt: Path, **changes: object) -> None:
    import json

    path = next(ckpt.glob("*/config.json"))
    meta = json.loads(path.read_text())
    for key, value in changes.items():
        if key in meta:
            meta[key] = value
        else:
            meta["config"][key] = value
    path.write_text(json.dumps(meta))


def _replace_weights(ckpt: Path, content: bytes) -> None:
    """Overwrite model.safetensors and update the recorded sha256, as a careless hand edit would."""
    import hashlib

    next(ckpt.glob("*/model.safetensors")).write_bytes(content)
    _edit_config(ckpt, weights_sha256=hashlib.sha256(content).hexdigest())


def _pickle_bytes(marker: Path) -> bytes:
    """A torch pickle that creates `marker` if anything ever unpickles it."""
    import io
    import pickle

    import torch

    class Payload:
        def __reduce__(self) -> tuple[object, tuple[str, str]]:
            return (open, (str(marker), "w"))

    buf = io.BytesIO()
    torch.save({"weight": torch.zeros(2), "payload": Payload()}, buf, pickle_module=pickle)
    return buf.getvalue()


def _nan_weights(ckpt: Path) -> bytes:
    """The checkpoint's own safetensors with one weight set to NaN, as a diverged run would write it."""
    from safetensors.torch import load_file, save

    state = load_file(str(next(ckpt.glob("*/model.safetensors"))))
    name = next(k for k, v in state.items() if v.is_floating_point())
    state[name] = state[name].clone().fill_(float("nan"))
    return save(state)


UNREADABLE = "not a readable safetensors file"
# (id, model, how the checkpoint is spoiled, what the one line must say)
CHECKPOINT_CASES = [
    ("lbpm-width-edited", "lbpm", lambda c, _: _edit_config(c, width_mult=0.5), "weights do not fit LBPM"),
    ("viking-encoding-edited", "viking", lambda c, _: _edit_config(c, encoding_size=96), "weights do not fit ViKiNG"),
    ("garbage-safetensors", "lbpm", lambda c, _: _replace_weights(c, b"\x00garbage" * 64), UNREADABLE),
    ("pickle-as-safetensors", "viking", lambda c, m: _replace_weights(c, _pickle_bytes(m)), UNREADABLE),
    ("unknown-config-key", "lbpm", lambda c, _: _edit_config(c, no_such_key=1), "cannot rebuild the model"),
    ("gbpm-kind-edited", "gbpm", lambda c, _: _edit_config(c, kind="global_model"), "cannot rebuild the model"),
    ("nan-weights", "viking", lambda c, _: _replace_weights(c, _nan_weights(c)), "NaN or infinite values"),
]


@pytest.mark.parametrize(
    "model, spoil, expected", [c[1:] for c in CHECKPOINT_CASES], ids=[c[0] for c in CHECKPOINT_CASES]
)
def test_a_checkpoint_that_does_not_load_is_refused_at_validate(
    tmp_path: Path, checkpoints: Path, capsys, model: str, spoil, expected: str
) -> None:
    import shutil

    shutil.copytree(checkpoints / model, tmp_path / "ck")
    marker = tmp_path / "unpickled"
    spoil(tmp_path / "ck", marker)
    if model == "gbpm":
        path = experiment(tmp_path, agent='global_model = { name = "gbpm", checkpoint = "ck" }')
    else:
        path = experiment(tmp_path, local=f'{{ name = "{model}", checkpoint = "ck" }}')
    before = files_under(tmp_path)
    for verb in ("validate", "run"):
        argv = ["eval", verb, str(path)] + (["--out", str(tmp_path / "o"), "--workers", "0"] if verb == "run" else [])
        start = time.perf_counter()
        code, text = run_cli(argv, capsys)
        assert_refused(code, text, expected, time.perf_counter() - start)
        assert "checkpoint" in text.split("hybridnav: error:")[1], text
    assert files_under(tmp_path) == before
    assert not marker.exists()


def test_the_unspoilt_checkpoints_are_valid(tmp_path: Path, checkpoints: Path, capsys) -> None:
    path = experiment(tmp_path, local='{ name = "lbpm", checkpoint = "ck" }')
    (tmp_path / "ck").symlink_to(checkpoints / "lbpm")
    code, text = run_cli(["eval", "validate", str(path)], capsys)
    assert code == 0, text


def test_a_checkpoint_is_rebuilt_once_per_content_in_a_process(tmp_path: Path, checkpoints: Path, monkeypatch) -> None:
    """`eval run` validates every checkpoint before its sweep; the same content is not rebuilt twice."""
    import shutil

    from hybridnav import checkpoint

    built: list[str] = []
    real = checkpoint.build_model
    monkeypatch.setattr(checkpoint, "build_model", lambda *a: built.append(a[1]) or real(*a))
    monkeypatch.setattr(checkpoint, "_VERIFIED", set())
    shutil.copytree(checkpoints / "viking", tmp_path / "a")
    shutil.copytree(checkpoints / "viking", tmp_path / "b")  # moved: same content
    for path in ("a", "b", "a"):
        checkpoint.verify_checkpoint(tmp_path / path)
    assert built == ["viking"]
    _replace_weights(tmp_path / "b", b"\x00garbage")  # new content is checked again
    with pytest.raises(HybridnavError, match="not a readable safetensors file"):
        checkpoint.verify_checkpoint(tmp_path / "b")
