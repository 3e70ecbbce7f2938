"""Training profiles in one place: the paper's settings, the cpu plan's, the quick check's and a test-sized one.

A profile fixes the optimiser settings, how many samples are used, and the model constructor
kwargs per model name. Command-line flags override the optimiser settings; the model kwargs are
saved in each checkpoint's config.json, so a table always says which profile produced it. A plugin
model declares its own kwargs per profile next to its class (`plugin_sizes`, docs/plugins.md section 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from hybridnav.errors import HybridnavError


@dataclass(frozen=True)
class Profile:
    name: str
    epochs: int
    batch_size: int
    lr: float
    max_train_samples: int | None  # None: every sample of the split
    max_val_samples: int | None
    models: dict[str, dict[str, Any]] = field(default_factory=dict)  # constructor kwargs per model name
    data: dict[str, dict[str, Any]] = field(default_factory=dict)  # TrainingData kwargs per model name
    model_epochs: dict[str, int] = field(default_factory=dict)  # per-model epochs, overriding `epochs`
    lr_schedule: str = "constant"  # see hybridnav.train.trainer.lr_at
    neighbour_run: int = 1  # local models: runs of consecutive samples per shuffle unit
    image_size: tuple[int, int] = (128, 96)  # (width, height) local models read the frames at
    channels_last: bool = False  # fp32 in channels_last memory format (docs/speed.md: 1.10-1.25x on this CPU)

    def model_kwargs(self, model: str) -> dict[str, Any]:
        """Constructor kwargs for `model`: the entry here for a built-in, else what a registered model
        declares for this profile next to its class (`plugin_sizes`), else none (its defaults)."""
        if model in self.models:
            return dict(self.models[model])
        return plugin_sizes(model, self.name)

    def data_kwargs(self, model: str) -> dict[str, Any]:
        return dict(self.data.get(model, {}))

    def epochs_for(self, model: str) -> int:
        return int(self.model_epochs.get(model, self.epochs))


# A profile a plugin need not declare, and the one it gets instead: the built-ins' `tiny` trains quick's widths,
# and `ship` the cpu profile's.
PROFILE_FALLBACK = {"tiny": "quick", "ship": "cpu"}


def plugin_sizes(model: str, profile: str) -> dict[str, Any]:
    """The per-profile constructor kwargs a registered local model declares next to its class, as a class
    attribute `profiles = {"quick": {...}, "cpu": {...}, "paper": {...}}`; {} when it declares none for
    `profile` (nor for PROFILE_FALLBACK's stand-in), or when `model` is no registered local model."""
    from hybridnav.registry import get, names

    if model not in names("local_model"):
        return {}
    factory = get("local_model", model)
    declared = getattr(factory, "profiles", None)
    if declared is None:
        return {}
    if not isinstance(declared, dict) or not all(isinstance(v, dict) for v in declared.values()):
        raise HybridnavError(
            f"local_model '{model}': its class attribute `profiles` must map profile names to constructor "
            f'kwargs, e.g. {{"cpu": {{"width": 32}}}}; got {type(declared).__name__}'
        )
    unknown = sorted(set(declared) - set(PROFILES))
    if unknown:
        raise HybridnavError(
            f"local_model '{model}': `profiles` names unknown profile(s) {', '.join(unknown)}; profiles: "
            f"{', '.join(PROFILES)}"
        )
    return dict(declared.get(profile, declared.get(PROFILE_FALLBACK.get(profile, ""), {})))


PROFILES: dict[str, Profile] = {
    # Dual-BEV Nav, Sec. IV: Adam, lr 5e-4, batch 32, 30 epochs; published model sizes.
    "paper": Profile("paper", epochs=30, batch_size=32, lr=5e-4, max_train_samples=None, max_val_samples=None),
    # Seconds on a CPU, for tests: narrow encoders, a few dozen samples, 2 epochs. Not for tables.
    "tiny": Profile(
        "tiny",
        epochs=2,
        batch_size=8,
        lr=5e-4,
        max_train_samples=64,
        max_val_samples=32,
        models={
            "gnm": {"width_mult": 0.25, "last_channel": 128, "obs_encoding_size": 64, "goal_encoding_size": 64},
            "viking": {
                "width_mult": 0.25,
                "last_channel": 128,
                "encoding_size": 64,
                "latent_dim": 16,
                "hidden_size": 64,
            },
            "lbpm": {
                "width_mult": 0.25,
                "depth_mult": 0.25,
                "bev_channels": 8,
                "lift_channels": 16,
                "fuse_channels": 16,
                "embed_dim": 32,
                "latent_dim": 8,
            },
            "gbpm": {"base_width": 8, "depth": 3},
            # head_channels is at width 1, like B0's 1280: width_mult 0.25 makes it 32
            "vint": {
                "width_mult": 0.25,
                "depth_mult": 0.25,
                "head_channels": 128,
                "encoding_size": 64,
                "num_layers": 2,
            },
            "nomad": {
                "width_mult": 0.25,
                "depth_mult": 0.25,
                "head_channels": 128,
                "encoding_size": 64,
                "num_layers": 2,
                "down_dims": [32, 64, 128],
                "step_embedding": 64,
            },
        },
        data={"gbpm": {"tile": 64, "tiles_per_epoch": 32}},
    ),
}
# `hybridnav reproduce --quick` and `hybridnav train --quick`: the tiny profile's narrow models trained long
# enough to beat chance in Table I (a few minutes per model on 2 CPU cores). lr 1e-3, not the paper's 5e-4:
# 4 epochs are too few for the smaller step. Still not for reported tables.
PROFILES["quick"] = Profile(
    "quick",
    epochs=4,
    batch_size=16,
    lr=1e-3,
    max_train_samples=512,
    max_val_samples=128,
    models=PROFILES["tiny"].models,
    data={"gbpm": {"tile": 64, "tiles_per_epoch": 128}},
)

# `hybridnav reproduce --plan cpu`: models that learn within an hour on 2 CPU cores, data, tables and
# closed loop included (docs/reproducing.md has the measured stage times and what each choice buys).
# - 64×48 frames: the trunk is most of a training step, and 128×96 costs several times as much (docs/reproducing.md);
#   GNM's own configs already train at 85×64.
# - width 0.5 encoders and the calibrated GNM sizes (last_channel 256, encodings 128), which reached
#   95% far/close in 8 epochs at lr 1e-3 when they were calibrated.
# - lr 1e-3 with a cosine schedule: the constant rate made GNM's test loss jump mid-run.
# - batches of runs of 8 consecutive samples, so a batch encodes about 75 distinct frames, not ~200.
# - LBPM: the goal stacked with the current view in the posterior (ViKiNG's q(z | o_w, o_t)), BEV layers
#   with GroupNorm, depth supervised from the simulator's depth images. See models/goal_encoders.py for why.
# - LBPM: 12 waypoints (3 s, about the 2.5 m reach of the arc-fan candidates; the paper gives no H) and
#   the best-of-16 prior coverage loss, so exploration candidates differ in direction, not just length.
# - ViKiNG (and GNM until its plain CNN, below): the distance loss weighted 0.1 instead of the published 0.01,
#   and the distance head normalised (it predicts (d − 10) / 5 steps). With the published weights their
#   MobileNetV2 distance heads sat at the labels' variance for most of the hour, and when they left it decided
#   their Table I rows; docs/reproducing.md has the probes that chose this.
# - channels_last in fp32: faster steps for the same figures (docs/speed.md, "Where a training step's time goes";
#   benchmarks/bench_train_step.py --breakdown), which pays for the baselines' extra epochs (a 10-epoch GNM probe
#   peaked at epoch 6 and then overfitted).
# - epochs: the hour goes where it buys most (docs/reproducing.md): LBPM still rose at its last epoch in
#   every measured run, and the baselines climb for longer than their old 5–6 epochs allowed.
_CPU_SIZES = {"width_mult": 0.5, "image_width": 64, "image_height": 48}
_CPU_DISTANCE = {"distance_weight": 0.1, "distance_mean": 10.0, "distance_std": 5.0}
# ViNT and NoMaD: the cpu plan trains them with --extended (the shipped ones came from it), at sizes taken from
# the baselines rather than calibrated by probes of their own. The encoders are the baselines' (width 0.5, depth
# 0.5, head_channels 512 at width 1, which width 0.5 makes a 256-channel head as GNM's last_channel, encoding
# 128). ViNT now takes GNM's steering settings instead (below). NoMaD's loss weighs distance by α = 1e-4;
# distance_weight 5000 makes α·w = 0.5 on the same normalised head: on tests/test_vint_nomad.py's toy drives
# α·w = 0.05 left its distance unlearnt in two seeds of three and 0.5 learnt it in every seed tried. NoMaD
# trains the profile's 5 epochs.
_CPU_TOKEN = {**_CPU_SIZES, "depth_mult": 0.5, "head_channels": 512, "encoding_size": 128}
# GNM and ViNT: what made their action heads turn (docs/reproducing.md, "Why the heads learn only the mean").
# - the plain CNN encoder (hybridnav.models.convnet) at width 1 in place of MobileNetV2 / EfficientNet-B0, which
#   at these sizes and this much data learned speed but never the comparison of the two views;
# - the published distance weight (0.01, on the normalised head): at 0.1 the distance loss, in steps², was five
#   times the action loss and the turn came later than the profile's epochs;
# - no heading terms in the action loss (heading_weight 0): with them the positions turned later too;
# - actions supervised for every goal 3–20 steps ahead (action_distances), not only 3–9, i.i.d. batches, and
#   half the batches mirrored left-right (hybridnav.train.local_data.mirrored).
_CPU_STEERING = {
    **_CPU_DISTANCE,  # its normalised head, at the published weight
    "distance_weight": 0.01,
    "encoder": "convnet",
    "width_mult": 1.0,
    "heading_weight": 0.0,
}
_CPU_STEERING_DATA = {"action_distances": (2, 21), "neighbour_run": 1, "mirror": True}
_CPU_TOKEN_MODELS = {
    "vint": {**_CPU_TOKEN, **_CPU_STEERING, "head_channels": 256},
    "nomad": {
        **_CPU_TOKEN,
        "distance_weight": 5000.0,
        "distance_mean": 10.0,
        "distance_std": 5.0,
        "down_dims": [32, 64, 128],
        "step_embedding": 128,
    },
}
PROFILES["cpu"] = Profile(
    "cpu",
    epochs=5,
    batch_size=32,
    lr=1e-3,
    max_train_samples=None,
    max_val_samples=1024,
    lr_schedule="cosine",
    neighbour_run=8,
    image_size=(64, 48),
    channels_last=True,
    models={
        "gnm": {
            **_CPU_SIZES,
            **_CPU_STEERING,
            "last_channel": 256,
            "obs_encoding_size": 128,
            "goal_encoding_size": 128,
        },
        "viking": {
            **_CPU_SIZES,
            **_CPU_DISTANCE,
            "last_channel": 256,
            "encoding_size": 128,
            "latent_dim": 16,
            "hidden_size": 128,
        },
        "lbpm": {
            **_CPU_SIZES,
            "depth_mult": 0.5,
            "bev_channels": 32,
            "lift_channels": 64,
            "fuse_channels": 64,
            "embed_dim": 128,
            "latent_dim": 16,
            "depth_supervision": True,
            "goal_encoder": "stacked",
            "free_bits": 0.1,
            "horizon": 12,
            "coverage_samples": 16,
        },
        "gbpm": {"base_width": 8, "depth": 4},
        **_CPU_TOKEN_MODELS,
    },
    model_epochs={"gnm": 7, "viking": 7, "lbpm": 5, "gbpm": 25, "vint": 7},
    data={"gbpm": {"tile": 96, "tiles_per_epoch": 640}, "gnm": _CPU_STEERING_DATA, "vint": _CPU_STEERING_DATA},
)

# The ship plan's: the cpu profile's models, optimiser and data keys on 4x the data, so each epoch is 4x the steps.
# Epochs where the data curve's validation flattened (docs/reproducing.md, "The learning curve in data"), still
# chosen on validation.
PROFILES["ship"] = replace(
    PROFILES["cpu"], name="ship", model_epochs={"gnm": 5, "viking": 5, "lbpm": 4, "gbpm": 25, "vint": 5, "nomad": 4}
)


def get_profile(name: str) -> Profile:
    if name not in PROFILES:
        raise HybridnavError(f"unknown training profile '{name}'; profiles: {', '.join(PROFILES)}")
    return PROFILES[name]
