"""The learning curve in data: Table I of one or more models at 1x, 2x, 4x ... the cpu plan's training worlds, with
the validation and test worlds held fixed (docs/reproducing.md, "The learning curve in data").

Every step resumes, so the same command finishes an interrupted curve:

1. `hybridnav data generate` with the cpu plan's recipe and as many worlds as the largest multiple needs, into
   OUT/worlds. World seeds are 0, 1, ...: the first 12 are the cpu plan's worlds.
2. For each multiple k, OUT/data-{k}x: hard links to the first 12 + 8 (k - 1) worlds, and a split.json that
   keeps the cpu plan's split of its 12 worlds (2 test, 2 validation, 8 training worlds) and adds every further
   world to training. So k times the training recordings, the same validation and test recordings.
3. `hybridnav train MODEL --profile cpu` on each folder (the cpu profile's epochs: each epoch is k times the
   steps), then `hybridnav eval offline` on its test split.
4. OUT/curve.md, OUT/curve.csv and OUT/curve.png.

    python docs/examples/data_curve/data_curve.py --out runs/curve --models gnm lbpm --multiples 1 2 4

On 2 cores it takes hours; docs/reproducing.md gives the measured run.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

CPU_WORLDS, CPU_TRAIN_WORLDS = 12, 8  # the cpu plan's worlds, and how many of them its split trains on
RECIPE = [
    *("--steps", "300", "--trajectories-per-world", "4", "--seed", "0"),
    *("--world-param", "size_m=120", "--world-param", "terrain=rough", "--world-param", "dt=0.125"),
    *("--explore-param", "goal_min=2.0", "--explore-param", "goal_max=6.0"),
]


def hybridnav(*argv: str) -> None:
    print("$ hybridnav " + " ".join(argv), flush=True)
    subprocess.run([sys.executable, "-m", "hybridnav.cli.main", *argv], check=True)


def worlds_for(multiple: int) -> int:
    return CPU_WORLDS + CPU_TRAIN_WORLDS * (multiple - 1)


def nested(worlds: Path, out: Path, multiple: int) -> Path:
    """OUT/data-{k}x: the first worlds_for(k) worlds as hard links, the cpu plan's split plus the extra worlds."""
    from hybridnav.data.split import make_split

    folder = out / f"data-{multiple}x"
    folder.mkdir(parents=True, exist_ok=True)
    manifest = json.loads((worlds / "manifest.json").read_text())
    keep = [w for w in manifest["worlds"] if w["seed"] < worlds_for(multiple)]
    for world in keep:
        for name in world["files"]:
            if not (folder / name).exists():
                os.link(worlds / name, folder / name)
    first = [Path(f).stem for w in keep if w["seed"] < CPU_WORLDS for f in w["files"]]
    extra = [Path(f).stem for w in keep if w["seed"] >= CPU_WORLDS for f in w["files"]]
    split = make_split(first)  # the cpu plan's split of its 12 worlds (its seed and fractions)
    doc = {
        "seed": split.seed,
        "test_fraction": split.test_fraction,
        "val_fraction": split.val_fraction,
        "train": sorted(split.train + extra),
        "val": split.val,
        "test": split.test,
    }
    (folder / "split.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    (folder / "manifest.json").write_text(json.dumps({**manifest, "worlds": keep}, indent=1), encoding="utf-8")
    return folder


def row(out: Path, model: str, multiple: int) -> dict[str, object]:
    table = json.loads((out / f"table1-{model}-{multiple}x" / "table1.json").read_text())["rows"][model]
    chosen = json.loads((out / f"{model}-{multiple}x" / "chosen.json").read_text())
    split = json.loads((out / f"data-{multiple}x" / "split.json").read_text())
    single = table.get("actions", {}).get("single", {})
    return {
        "model": model,
        "multiple": multiple,
        "train_recordings": len(split["train"]),
        "epoch": chosen["epoch"],
        "val_far_close": 100 * chosen["selection"]["value"],
        "test_far_close": table["far_close"][0],
        "test_low": table["far_close"][1],
        "test_high": table["far_close"][2],
        "ade": single.get("ade", float("nan")),
        "sideways_r": single.get("sideways_r", float("nan")),
    }


def plot(rows: list[dict[str, object]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for k, model in enumerate(sorted({str(r["model"]) for r in rows})):
        mine = [r for r in rows if r["model"] == model]
        x = np.array([r["train_recordings"] for r in mine], dtype=float)
        test = np.array([r["test_far_close"] for r in mine], dtype=float)
        err = np.array([[t - r["test_low"], r["test_high"] - t] for t, r in zip(test, mine)], dtype=float).T
        colour = f"C{k}"
        left.errorbar(x, test, yerr=err, marker="o", capsize=3, color=colour, label=f"{model} test (95% CI)")
        left.plot(x, [r["val_far_close"] for r in mine], "--", marker="x", color=colour, label=f"{model} validation")
        right.plot(x, [r["sideways_r"] for r in mine], marker="o", color=colour, label=model)
    ticks = sorted({int(r["train_recordings"]) for r in rows})
    left.set(xscale="log", xlabel="training recordings (75 s each)", ylabel="far/close (%)", title="Table I")
    right.set(xscale="log", xlabel="training recordings", ylabel="sideways r", title="actions: sideways r (test)")
    right.axhline(0.5, color="grey", linestyle=":", label="target 0.5")
    for ax in (left, right):
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--models", nargs="+", default=["gnm"])
    parser.add_argument("--multiples", nargs="+", type=int, default=[1, 2, 4])
    parser.add_argument("--workers", type=int, default=2, help="data generation's worker processes")
    args = parser.parse_args()
    out: Path = args.out
    worlds = out / "worlds"
    hybridnav("data", "generate", "--out", str(worlds), "--worlds", str(worlds_for(max(args.multiples))), *RECIPE,
              "--workers", str(args.workers))  # fmt: skip
    rows = []
    for multiple in args.multiples:
        data = nested(worlds, out, multiple)
        for model in args.models:
            hybridnav(
                "train", model, "--data", str(data), "--profile", "cpu", "--out", str(out / f"{model}-{multiple}x")
            )
            table = out / f"table1-{model}-{multiple}x"
            if not (table / "table1.json").is_file():
                hybridnav("eval", "offline", "--data", str(data), "--models", f"{model}={out / f'{model}-{multiple}x'}",
                          "--out", str(table))  # fmt: skip
            rows.append(row(out, model, multiple))
    with (out / "curve.csv").open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| model | × | training recordings | kept epoch | val far/close | test far/close | ADE (m) | sideways r |"]
    lines.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['multiple']} | {r['train_recordings']} | {r['epoch']} | {r['val_far_close']:.2f} | "
            f"{r['test_far_close']:.2f} [{r['test_low']:.2f}–{r['test_high']:.2f}] | {r['ade']:.3f} | "
            f"{r['sideways_r']:+.2f} |"
        )
    (out / "curve.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    plot(rows, out / "curve.png")
    print("\n".join(lines))
    print(f"wrote {out / 'curve.md'}, {out / 'curve.csv'} and {out / 'curve.png'}")


if __name__ == "__main__":
    main()
