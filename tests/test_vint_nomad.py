"""ViNT and NoMaD: published layout, the LearnedLocalModel contract, the scheduler, round trip, ONNX Runtime,
and that each learns on a tiny pose-rendered set (measured on held-out drives)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hybridnav.baselines.nomad import NoMaD
from hybridnav.baselines.vint import ViNT
from hybridnav.checkpoint import load_model, save_checkpoint
from hybridnav.data.recon import record_to_trajectories
from hybridnav.data.samples import SampleIndex
from hybridnav.data.synthetic import drive, synthetic_record
from hybridnav.errors import HybridnavError
from hybridnav.models.diffusion import DDPMSchedule
from hybridnav.registry import create
from hybridnav.types import DecisionInput

W, H = 32, 24  # far below the paper's 128×96: the models take the size as a parameter
TINY = dict(
    width_mult=0.25,
    depth_mult=0.25,
    head_channels=64,
    encoding_size=32,
    num_layers=1,
    num_heads=2,
    image_width=W,
    image_height=H,
)
TINY_VINT = dict(TINY, context_size=3, horizon=5)
TINY_NOMAD = dict(TINY, context_size=3, horizon=8, down_dims=(16, 32), step_embedding=16)


def drives(seeds: range, n: int = 40) -> list:
    out = []
    for i in seeds:
        pos, yaw = drive(n, 1.0, 0.3 * np.sin(i + 1.0), start=(4.0 * i, 2.0 * (i % 3), 0.5 * i))
        rec = synthetic_record(pos, yaw, width=W, height=H, with_depth=False, seed=i)
        out += record_to_trajectories(Path(f"d{i}.hdf5"), f"d{i}", rec, W, H, 2)
    return out


def index(seeds: range, horizon: int, seed: int = 0) -> SampleIndex:
    return SampleIndex(drives(seeds), context_size=3, horizon=horizon, max_distance=12, negative_prob=0.0, seed=seed)


@pytest.fixture(scope="module")
def batch() -> dict[str, torch.Tensor]:
    samples = index(range(2), horizon=8)
    out = samples.batch(np.linspace(0, len(samples) - 1, 8).round().astype(int))
    out["action_mask"] = torch.ones(8)
    return out


def first_decision(batch: dict[str, torch.Tensor], goal: bool = True) -> DecisionInput:
    frames = batch["frames"]
    return DecisionInput(
        current=frames[batch["current_idx"][0]],
        context=frames[batch["context_idx"][0]],
        goal=frames[batch["goal_idx"][0]] if goal else None,
    )


def test_published_layouts() -> None:
    vint = ViNT()
    assert vint.context_size == 5 and vint.horizon == 5 and vint.compress_obs.out_features == 512
    assert vint.obs_encoder.trunk.conv_stem.in_channels == 3 and vint.goal_encoder.trunk.conv_stem.in_channels == 6
    assert vint.obs_encoder.out_dim == 1280 and len(vint.transformer.blocks) == 4
    block = vint.transformer.blocks[0]
    assert block.heads == 4 and block.ff[0].out_features == 4 * 512
    assert [m.out_features for m in vint.mlp if isinstance(m, torch.nn.Linear)] == [512, 256, 128, 64, 32]
    assert vint.mlp[0].in_features == 7 * 512 and vint.action_head.out_features == 20
    nomad = NoMaD()
    assert nomad.context_size == 3 and nomad.horizon == 8 and nomad.compress_obs.out_features == 256
    assert nomad.schedule.steps == 10 and nomad.goal_mask_prob == 0.5 and nomad.alpha == 1e-4
    assert [level[0].block1[0].out_channels for level in nomad.noise_net.down] == [64, 128, 256]
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in nomad.modules())  # GroupNorm, as published


@pytest.mark.parametrize("cls,kwargs", [(ViNT, TINY_VINT), (NoMaD, TINY_NOMAD)])
def test_shapes_and_loss_parts(batch, cls, kwargs) -> None:
    model = cls(**kwargs)
    b = {**batch, "waypoints": batch["waypoints"][:, : kwargs["horizon"]]}
    loss, parts = model.loss(b)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert set(parts) == ({"distance_mse", "action_mse"} if cls is ViNT else {"distance_mse", "diffusion_mse"})
    assert model.eval().predict_distance(b).shape == (8,)


def test_vint_proposes_one_candidate_and_needs_a_goal(batch) -> None:
    model = ViNT(**TINY_VINT).eval()
    cand = model.propose(first_decision(batch), 8)
    assert cand.waypoints.shape == (1, 5, 4) and np.isnan(cand.gnss_offset).all() and np.isfinite(cand.distance).all()
    np.testing.assert_allclose(np.linalg.norm(cand.waypoints[0, :, 2:], axis=-1), 1.0, atol=1e-5)
    first = {k: (v if k == "frames" else v[:1]) for k, v in batch.items()}
    with torch.no_grad():
        assert np.allclose(cand.distance, model.predict_distance(first).numpy(), atol=1e-5)
    with pytest.raises(HybridnavError, match="exploration"):
        model.propose(first_decision(batch, goal=False), 8)


def test_nomad_explores_with_k_distinct_samples_batched_per_step(batch) -> None:
    model = NoMaD(**TINY_NOMAD).eval()
    calls: list[int] = []
    model.noise_net.register_forward_hook(lambda _m, args, _out: calls.append(args[0].shape[0]))
    torch.manual_seed(0)
    explore = model.propose(first_decision(batch, goal=False), 6)
    assert calls == [6] * 10  # 10 denoising steps, each one U-Net call over all K samples
    assert explore.waypoints.shape == (6, 8, 4) and explore.gnss_offset.shape == (6, 2)
    assert np.isfinite(explore.waypoints).all() and np.isnan(explore.gnss_offset).all()
    assert np.array_equal(explore.distance, np.zeros(6))  # no goal, no distance: the selector ranks on the map
    assert len({tuple(np.round(w.ravel(), 6)) for w in explore.waypoints}) == 6 and explore.spread() > 0
    np.testing.assert_allclose(np.linalg.norm(explore.waypoints[..., 2:], axis=-1), 1.0, atol=1e-5)
    torch.manual_seed(0)
    assert np.array_equal(model.propose(first_decision(batch, goal=False), 6).waypoints, explore.waypoints)
    nav = model.propose(first_decision(batch), 3)
    first = {k: (v if k == "frames" else v[:1]) for k, v in batch.items()}
    with torch.no_grad():
        expected = model.predict_distance(first).numpy()
    assert nav.waypoints.shape == (3, 8, 4) and np.allclose(nav.distance, expected[0], atol=1e-5)
    with pytest.raises(HybridnavError, match="num_candidates"):
        model.propose(first_decision(batch), 0)


def test_nomad_goal_distance_is_its_proposals_distance_without_a_single_denoising_step(batch) -> None:
    """What topological localisation asks of every node: the distance head alone, the same number propose gives."""
    model = NoMaD(**TINY_NOMAD).eval()
    calls: list[int] = []
    model.noise_net.register_forward_hook(lambda _m, args, _out: calls.append(args[0].shape[0]))
    distance = model.goal_distance(first_decision(batch))
    assert calls == []
    assert distance == pytest.approx(float(model.propose(first_decision(batch), 2).distance[0]), abs=1e-6)
    with pytest.raises(HybridnavError, match="no goal image"):
        model.goal_distance(first_decision(batch, goal=False))


def test_nomad_goal_mask_hides_the_goal() -> None:
    model = NoMaD(**TINY_NOMAD).eval()
    tokens = torch.randn(2, 5, 32)
    other = tokens.clone()
    other[:, -1] = torch.randn(2, 32)  # another goal
    masked = torch.ones(2)
    with torch.no_grad():
        assert torch.allclose(model.fuse(tokens, masked), model.fuse(other, masked), atol=1e-6)
        assert not torch.allclose(model.fuse(tokens, 1 - masked), model.fuse(other, 1 - masked))


def test_nomad_action_normalisation_round_trips() -> None:
    model = NoMaD(**TINY_NOMAD)
    pos, yaw = drive(9, 1.0, 0.4)
    waypoints = torch.tensor(np.c_[pos[1:], np.cos(yaw[1:]), np.sin(yaw[1:])], dtype=torch.float32)[None]
    back = model.waypoints_from(model.normalise_actions(waypoints))
    assert torch.allclose(back[..., :2], waypoints[..., :2], atol=1e-5)
    assert float(model.normalise_actions(waypoints).abs().max()) <= 1.0


def test_nomad_rejects_a_horizon_the_unet_cannot_halve() -> None:
    with pytest.raises(HybridnavError, match="horizon 5 must divide by 2"):
        NoMaD(**{**TINY_NOMAD, "horizon": 5})


def test_schedule_matches_diffusers_ddpm() -> None:
    diffusers = pytest.importorskip("diffusers")
    ref = diffusers.DDPMScheduler(
        num_train_timesteps=10, beta_schedule="squaredcos_cap_v2", clip_sample=True, prediction_type="epsilon"
    )
    ours = DDPMSchedule(10)
    assert torch.allclose(ref.alphas_cumprod, ours.alphas_cumprod, atol=1e-7)
    gen = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(4, 8, 2, generator=gen), torch.randn(4, 8, 2, generator=gen)
    t = torch.arange(4) * 3
    assert torch.allclose(ref.add_noise(x0, eps, t), ours.add_noise(x0, eps, t), atol=1e-6)
    ref.set_timesteps(10)
    assert ref.timesteps.tolist() == list(reversed(range(10)))
    x_ref = x_ours = torch.randn(4, 8, 2, generator=gen)
    for step in ref.timesteps.tolist():
        eps = torch.randn(4, 8, 2, generator=gen)
        noise = torch.randn(4, 8, 2, generator=torch.Generator().manual_seed(step))
        x_ref = ref.step(eps, step, x_ref, generator=torch.Generator().manual_seed(step)).prev_sample
        x_ours = ours.step(eps, step, x_ours, noise=noise)
    assert torch.allclose(x_ref, x_ours, atol=1e-5)


@pytest.mark.parametrize("name,kwargs", [("vint", TINY_VINT), ("nomad", TINY_NOMAD)])
def test_wrong_image_size_is_a_clear_error(batch, name, kwargs) -> None:
    model = create("local_model", name, **kwargs).eval()
    bad = dict(batch, frames=torch.rand(batch["frames"].shape[0], 3, 48, 64))
    with pytest.raises(HybridnavError, match=rf"expected \(N, 3, {H}, {W}\)"):
        model.predict_distance(bad)


@pytest.mark.parametrize("name,kwargs", [("vint", TINY_VINT), ("nomad", TINY_NOMAD)])
def test_checkpoint_round_trip_same_outputs(tmp_path, batch, name, kwargs) -> None:
    model = create("local_model", name, **kwargs)
    b = {**batch, "waypoints": batch["waypoints"][:, : kwargs["horizon"]]}
    model.loss(b)[0].backward()
    model.eval()
    save_checkpoint(tmp_path, model, name)
    loaded = load_model(tmp_path)
    assert type(loaded) is type(model) and loaded.config() == model.config()
    assert torch.equal(model.predict_distance(b), loaded.predict_distance(b))


@pytest.mark.parametrize("name,kwargs", [("vint", TINY_VINT), ("nomad", TINY_NOMAD)])
def test_onnxruntime_gives_the_torch_candidates(batch, name, kwargs) -> None:
    pytest.importorskip("onnxruntime")
    torch.manual_seed(0)
    model = create("local_model", name, **kwargs).eval()

    def step(runtime: str, goal: bool) -> object:
        model.set_runtime(runtime)
        torch.manual_seed(1)  # NoMaD samples its noise from the global generator
        return model.propose(first_decision(batch, goal), 4)

    for goal in (True, False) if name == "nomad" else (True,):
        eager, exported = step("torch", goal), step("onnxruntime", goal)
        np.testing.assert_allclose(eager.waypoints, exported.waypoints, atol=1e-4, rtol=0)
        np.testing.assert_allclose(eager.distance, exported.distance, atol=1e-3, rtol=0)


@pytest.mark.parametrize("cls,kwargs", [(ViNT, TINY_VINT), (NoMaD, TINY_NOMAD)])
def test_cached_tokens_give_the_cold_candidates_on_a_sliding_window(cls, kwargs) -> None:
    torch.manual_seed(0)
    cached = cls(**kwargs).eval()
    cold = cls(**{**kwargs, "cache_size": 0}).eval()
    cold.load_state_dict(cached.state_dict())
    frames = torch.rand(8, 3, H, W, generator=torch.Generator().manual_seed(1))
    p = kwargs["context_size"]
    for t in range(p, 7):
        decision = DecisionInput(
            current=frames[t], context=frames[t - p : t], goal=frames[7], frame_ids=list(range(t - p, t + 1))
        )
        torch.manual_seed(t)
        a = cached.propose(decision, 3)
        torch.manual_seed(t)
        b = cold.propose(decision, 3)
        np.testing.assert_allclose(a.waypoints, b.waypoints, atol=1e-5)
        np.testing.assert_allclose(a.distance, b.distance, atol=1e-5)
    assert cached.token_cache.stats == {"hits": 3 * p, "misses": p + 1 + 3}  # one new frame a step after the first
    cached.train()
    assert not cached.token_cache.entries  # new weights, no stale tokens


# Learning: a hundred steps of a tiny model on 16 drives, measured on three held-out ones. The distance loss is
# weighted so that α·w = 0.5 for both models: at α·w = 0.05 (GNM's cpu-plan weight) NoMaD's distance learned in
# one of three seeds and ViNT's MSE fell in two; at 0.5 ViNT learned in every seed tried at lr 2e-3, and NoMaD at
# lr 1e-3 (at 2e-3 its distance loss fell, then climbed back in two seeds of three).
STEPS = 100  # about 20 s a model on one niced core


class HeldOut:
    """Table I's far/close on held-out drives: every anchor gets a close goal (≤ 4 steps) and a far one
    (8–12 steps), from two seeded SampleIndexes; a pair is right when the far goal is predicted farther."""

    def __init__(self, horizon: int) -> None:
        held = drives(range(10, 13))
        common = dict(context_size=3, horizon=horizon, negative_prob=0.0)
        self.close = SampleIndex(held, max_distance=4, seed=1, **common)
        self.far = SampleIndex(held, min_distance=8, max_distance=12, seed=2, **common)
        keys = lambda s: s.traj_index * 10_000 + s.time  # noqa: E731
        close_at = {k: i for i, k in enumerate(keys(self.close))}
        self.pairs = np.array([(close_at[k], j) for j, k in enumerate(keys(self.far)) if k in close_at])
        self.batches = [s.batch(np.arange(len(s))) for s in (self.close, self.far)]

    def scores(self, model: torch.nn.Module) -> dict:
        with torch.no_grad():
            close, far = (model.predict_distance(b).numpy() for b in self.batches)
        labels = np.concatenate([self.close.distance, self.far.distance])
        return {
            "mse": float(np.mean((np.concatenate([close, far]) - labels) ** 2)),
            "far_close": float(np.mean(far[self.pairs[:, 1]] > close[self.pairs[:, 0]])),
        }


def train_tiny(model: torch.nn.Module, horizon: int, measure, lr: float, steps: int = STEPS) -> tuple[dict, dict]:
    """`steps` AdamW steps on batches of 48 training samples; `measure(model)` before and after, in eval mode."""
    train = index(range(16), horizon)
    full = train.batch(np.arange(len(train)))
    model.eval()
    before = measure(model)
    torch.manual_seed(0)
    opt = torch.optim.AdamW(model.parameters(), lr=lr)
    rng = np.random.default_rng(0)
    model.train()
    for _ in range(steps):
        ids = torch.from_numpy(rng.choice(len(train), size=min(48, len(train)), replace=False))
        loss, _ = model.loss({**full, **{k: v[ids] for k, v in full.items() if k != "frames"}})
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    return before, measure(model)


def test_tiny_vint_learns_distance_on_held_out_drives() -> None:
    held_out = HeldOut(horizon=5)
    torch.manual_seed(0)
    model = ViNT(**{**TINY_VINT, "dropout": 0.0, "distance_mean": 6.0, "distance_std": 3.0, "distance_weight": 1.0})
    before, after = train_tiny(model, 5, held_out.scores, lr=2e-3)
    # measured, seeds 0-2: MSE 17.7 → 1.3-1.7 steps², far/close 0% → 100% (chance 50%)
    assert after["mse"] < 0.5 * before["mse"] and after["far_close"] >= 0.85, (before, after)


def test_tiny_nomad_learns_denoising_and_distance_on_held_out_drives() -> None:
    held_out = HeldOut(horizon=8)

    def measure(model: NoMaD) -> dict:
        scores = held_out.scores(model)
        state = torch.random.get_rng_state()
        torch.manual_seed(123)  # the same noise, steps and goal masks before and after training
        with torch.no_grad():
            scores["diffusion_mse"] = float(
                np.mean([model.loss(b)[1]["diffusion_mse"] for b in held_out.batches for _ in range(2)])
            )
        torch.random.set_rng_state(state)
        return scores

    torch.manual_seed(0)
    model = NoMaD(
        **{**TINY_NOMAD, "dropout": 0.0, "distance_mean": 6.0, "distance_std": 3.0, "distance_weight": 5000.0}
    )
    before, after = train_tiny(model, 8, measure, lr=1e-3)
    # measured, four seeds: distance MSE 18 → 3.5-10.8 steps², far/close about 45% → 90-100%; denoising MSE 1.2 → 0.1
    assert after["diffusion_mse"] < 0.6 * before["diffusion_mse"], (before, after)
    assert after["mse"] < 0.75 * before["mse"] and after["far_close"] >= 0.8, (before, after)
    torch.manual_seed(0)
    explore = model.propose(first_decision(held_out.batches[0], goal=False), 8)
    assert len({tuple(np.round(w.ravel(), 5)) for w in explore.waypoints}) == 8  # denoised samples differ


def test_train_cli_and_table1_carry_vint_and_nomad(tmp_path) -> None:
    """`hybridnav train vint|nomad --profile tiny` writes a checkpoint Table I scores, in rows after LBPM's, with no
    paper figures beside them (Dual-BEV Nav does not report these models)."""
    from hybridnav.cli.main import main
    from hybridnav.data.recon import write_recon

    data = tmp_path / "recon"
    for i in range(5):
        pos, yaw = drive(40, 1.0, 0.1 * (i - 2), start=(5.0 * i, 0.0, 0.3 * i))
        write_recon(
            data / f"jackal_2019-08-02-16-23-{i:02d}_0_r00.hdf5",
            synthetic_record(pos, yaw, width=64, height=48, with_depth=False, seed=i),
        )
    size = ["--model-param", f"image_width={W}", "--model-param", f"image_height={H}"]
    for name in ("nomad", "vint"):
        out = tmp_path / name
        assert (
            main(["train", name, "--profile", "tiny", "--epochs", "1", "--data", str(data), "--out", str(out), *size])
            == 0
        )
    models = [f"nomad={tmp_path / 'nomad'}", f"vint={tmp_path / 'vint'}"]
    assert main(["eval", "offline", "--data", str(data), "--models", *models, "--out", str(tmp_path / "t1")]) == 0
    table1 = (tmp_path / "t1" / "table1.md").read_text().split("## Actions")[0]  # the actions table follows
    rows = [line for line in table1.splitlines() if line.startswith("| ")]
    labels = [row.split("|")[1].strip() for row in rows[1:] if not row.startswith("| ---")]
    assert labels[:2] == ["vint", "nomad"], labels
    assert all(row.rstrip(" |").endswith("—") for row in rows if row.split("|")[1].strip() in ("vint", "nomad"))


def _drive_stack(planner, goal_images: bool, steps: int = 10) -> list:
    """A short episode of the navigation stack on the fake world, with the fusion selector on the world's
    true map: the same stack every local model runs in, no special case for these two."""
    import fake_components as fakes

    from hybridnav.nav.stack import Mission, NavigationStack, Robot
    from hybridnav.types import PrivilegedInputs

    stack = NavigationStack(planner, create("selector", "fusion"), fakes.Pursuit(), global_model=fakes.Truth())
    world = fakes.FakeWorld(obstacles=2)
    obs, _ = world.reset(seed=0, options={"start": (-5.0, 0.0, 0.0)})
    goal_view = (np.random.default_rng(0).random((24, 32, 3)) * 255).astype(np.uint8)
    mission = Mission(world.georef.to_latlon(np.array([[5.0, 0.0]])), goal_images=[goal_view] if goal_images else None)
    stack.reset(
        obs,
        Robot(world.camera, world.georef, world.dt),
        mission,
        overhead=world.overhead_map(),
        privileged=PrivilegedInputs(world.cost_grid()),
    )
    decisions = []
    for _ in range(steps):
        obs, _ = world.step(stack.act(obs), render=stack.wants_image(obs.time + world.dt))
        if stack.last_decision is not None and (not decisions or stack.last_decision is not decisions[-1]):
            decisions.append(stack.last_decision)
    return decisions


@pytest.mark.parametrize("goal_images", [False, True])
def test_nomad_drives_in_the_stack_exploring_and_to_goal_images(goal_images) -> None:
    torch.manual_seed(0)
    decisions = _drive_stack(NoMaD(**TINY_NOMAD).eval(), goal_images)
    assert decisions and all(len(d.candidates) == 8 for d in decisions)  # StackConfig's K
    assert all((d.candidates.distance == 0).all() != goal_images for d in decisions)


def test_vint_drives_in_the_stack_to_goal_images() -> None:
    decisions = _drive_stack(ViNT(**TINY_VINT).eval(), goal_images=True)
    assert decisions and all(len(d.candidates) == 1 for d in decisions)


@pytest.mark.slow
def test_tiny_nomad_samples_concentrate_as_it_learns() -> None:
    """400 steps (about 80 s): exploration samples from one view gather (spread 6 m after 100 steps, 0.8 m
    measured after 400) and goal-conditioned samples end near the label (median 0.6 m off, labels about 2 m out)."""
    held_out = HeldOut(horizon=8)
    torch.manual_seed(0)
    model = NoMaD(
        **{**TINY_NOMAD, "dropout": 0.0, "distance_mean": 6.0, "distance_std": 3.0, "distance_weight": 5000.0}
    )
    train_tiny(model, 8, held_out.scores, lr=1e-3, steps=400)
    batch, samples = held_out.batches[0], held_out.close
    spreads, errors = [], []
    for i in range(0, len(samples), 10):
        frames = batch["frames"]
        context, current = frames[batch["context_idx"][i]], frames[batch["current_idx"][i]]
        torch.manual_seed(i)
        spreads.append(model.propose(DecisionInput(current=current, context=context), 8).spread())
        goal = frames[batch["goal_idx"][i]]
        ends = model.propose(DecisionInput(current=current, context=context, goal=goal), 8).waypoints[:, -1, :2]
        errors.append(np.linalg.norm(ends.mean(axis=0) - samples.waypoints[i, -1, :2]))
    assert np.median(spreads) < 1.5 and np.median(errors) < 1.0, (np.median(spreads), np.median(errors))
