"""The report's comparisons: one-setting ablations, paired agent-vs-agent tests, the paper's ordering claims,
checkpoint provenance and failed episodes."""

from __future__ import annotations

import json
from typing import Any

from hybridnav.eval.closed_loop.code_identity import short_hash
from hybridnav.eval.closed_loop.store import CODE, PROVENANCE
from hybridnav.eval.provenance import CheckpointProvenance, epoch_text
from hybridnav.eval.report.grouping import (
    component_name,
    episode_barn,
    episode_spl,
    learned_local_model,
    one_setting_groups,
    paper_key,
)
from hybridnav.eval.report.paired import compare, in_every_seed
from hybridnav.eval.report.paper import CLAIM_ALPHA, PAPER_NAMES, PAPER_ORDER, PAPER_TABLE2
from hybridnav.eval.report.tables import ReportTables
from hybridnav.eval.table import Table, fmt_interval, fmt_mean, fmt_rate, numbers


class Report(ReportTables):
    """Every table of report.md; the comparisons build on the per-agent tables' rows."""

    def ablations(self) -> list[Table]:
        tables = []
        for key, members in one_setting_groups(self.agent_configs):
            common = set.intersection(*({r.scenario for r in self._of(a)} for a, _ in members))
            t = Table(
                f"Ablation over agents: {key}",
                ["agent", key, "episodes", "success", "SPL", "BARN score", "collisions"],
                f"Agents identical except for this setting; pooled over the scenarios they all ran: "
                f"{', '.join(sorted(common)) or 'none'}.",
            )
            for agent, value in members:
                mine = [r for r in self._of(agent) if r.scenario in common]
                t.add(
                    agent,
                    value,
                    len(mine),
                    fmt_rate(sum(bool(r.metrics["success"]) for r in mine), len(mine)),
                    fmt_mean(numbers([episode_spl(r) for r in mine]), 2),
                    fmt_mean(numbers([episode_barn(r) for r in mine]), 3),
                    fmt_mean(numbers([r.metrics.get("collisions") for r in mine]), 2),
                )
            tables.append(t)
        for key, members in one_setting_groups(self.scenario_configs):
            t = Table(
                f"Ablation over scenarios (degradation): {key}",
                ["scenario", key, *self.agents],
                "Scenarios identical except for this setting (same episodes drawn); success per agent.",
            )
            for scenario, value in members:
                cells = []
                for agent in self.agents:
                    mine = [r for r in self.ok if r.agent == agent and r.scenario == scenario]
                    cells.append(fmt_rate(sum(bool(r.metrics["success"]) for r in mine), len(mine)))
                t.add(scenario, value, *cells)
            tables.append(t)
        return tables

    def provenance(self) -> Table | None:
        """The weights and files behind each agent, as the sweep read them; None when no agent has any."""
        t = Table(
            "Checkpoint provenance",
            ["agent", "input", "model", "checkpoint", "epoch", "sha256", "config", "decision runtime"],
            "What each agent ran with, read when its sweep started: the checkpoint directory chosen.json (else "
            "latest.json) named, its epoch, the first 12 hex digits of the sha256 of model.safetensors (of the "
            "file, for a file input) and the model's constructor config; and what ran the local planner's "
            "decision step (the stack's local_runtime as resolved in the episodes). Rows `ROLE code` give each "
            "component's code identity as its episodes stored it: its modules, a 12-digit hash of their sources' "
            "sha256 and the version of the distribution that ships it (none for a plugin loaded from a .py file);"
            " stores written before code identity was recorded have no such rows.",
        )
        for agent in self.agents:
            config = self.agent_configs[agent]
            mine = [r for r in self.rows if r.agent == agent]
            # Every distinct set of inputs the agent's episodes ran with: several when its checkpoint is a pool
            # of training seeds, each named with its count of episodes.
            runs: dict[str, list[Any]] = {}
            for r in mine:
                runs.setdefault(json.dumps(r.agent_config.get(PROVENANCE, {}), sort_keys=True), []).append(r)
            pooled = len(runs) > 1
            inputs = config.get(PROVENANCE, {})
            runtime = (
                " / ".join(sorted({str(r.metrics["local_runtime"]) for r in mine if "local_runtime" in r.metrics}))
                or "not recorded"
            )
            first = json.loads(next(iter(runs))) if runs else inputs
            entries = [(k, p) for k, p in sorted(first.items()) if not (pooled and k == "local_model.checkpoint")]
            if pooled:
                for text, rows in runs.items():
                    ckpt = json.loads(text).get("local_model.checkpoint")
                    if ckpt is not None:
                        entries.append((f"local_model.checkpoint ({len(rows)} episodes)", ckpt))
            for key, prov in entries:
                if "weights_sha256" in prov:
                    p = CheckpointProvenance(**prov)
                    t.add(
                        agent,
                        key,
                        p.name,
                        p.location(),
                        epoch_text(p),
                        p.short_hash,
                        p.config_text() or "none",
                        runtime,
                    )
                else:
                    t.add(agent, key, "file", prov["path"], "–", prov.get("sha256", "–")[:12], "–", runtime)
            for role, code in sorted(config.get(CODE, {}).items()):
                modules = ", ".join(sorted(code.get("modules", {}))) or "–"
                version = f"version {code.get('version') or 'none'}"
                t.add(agent, f"{role} code", code.get("name", "?"), modules, "–", short_hash(code), version, runtime)
            checkpoint = (config.get("local_model") or {}).get("checkpoint")
            learned = learned_local_model(mine, config)
            if learned and "local_model.checkpoint" not in inputs:
                t.add(
                    agent,
                    "local_model.checkpoint",
                    component_name(config, "local_model"),
                    checkpoint or "none (random init)",
                    "–",
                    "not recorded" if checkpoint else "–",
                    "–",
                    runtime,
                )
        return t if t.rows else None

    def versus(self) -> Table | None:
        """Every pair of agents on their shared episodes; None with fewer than two agents sharing any."""
        t = Table(
            "Paired comparisons (A vs B)",
            [
                "A",
                "B",
                "shared episodes",
                "A success",
                "B success",
                "A − B success (pp)",
                "A only / B only",
                "McNemar p",
                "both succeeded",
                "path length A/B",
                "by training seed",
            ],
            "Episodes paired by scenario, world and seed (the same start and goals), both run to the end. "
            "A − B: difference of success shares in percentage points [bootstrap 95% CI over pairs]; McNemar "
            "p: two-sided exact binomial test on the discordant pairs, not corrected for the number of pairs "
            "compared; path length A/B: geometric mean of per-episode ratios over the episodes both "
            "succeeded in [bootstrap 95% CI]; below 1, A's paths were shorter. By training seed: when an agent "
            "pools checkpoints of several training seeds, A − B within each seed's share of the episodes, and "
            "whether the ordering holds in every seed.",
        )
        for i, a in enumerate(self.agents):
            for b in self.agents[i + 1 :]:
                c = compare(a, b, self.rows)
                if c is None:
                    continue
                t.add(
                    a,
                    b,
                    c.shared,
                    f"{c.a_successes}/{c.shared}",
                    f"{c.b_successes}/{c.shared}",
                    fmt_interval(c.difference, 0, 100.0),
                    f"{c.a_only} / {c.b_only}",
                    f"{c.p_value:.3g}",
                    c.both,
                    fmt_interval(c.length_ratio),
                    in_every_seed(c.by_checkpoint),
                )
        return t if t.rows else None

    def claims(self) -> Table | None:
        """The paper's ordering claims, each a paired test between agents that reproduce the paper's rows."""
        by_row = {key: [a for a in self.agents if paper_key(self.agent_configs[a]) == key] for key in PAPER_ORDER}
        t = Table(
            "The paper's claims, tested",
            ["claim (paper's Table II)", "A", "B", "shared episodes", "A − B success (pp)", "McNemar p", "verdict"],
            f"Each claim 'A succeeds more often than B' from the paper's ordering, tested on the episodes both "
            f"agents ran (as in the paired table): supported when A − B > 0 with exact McNemar p < "
            f"{CLAIM_ALPHA}, contradicted when A − B < 0 with p < {CLAIM_ALPHA}, else not resolved at this "
            "sample size. Only agents that reproduce a paper row count (no global planner; the fusion cost "
            "as printed).",
        )
        for i, hi in enumerate(PAPER_ORDER):
            for lo in PAPER_ORDER[i + 1 :]:
                paper = (
                    f"{PAPER_NAMES[hi]} > {PAPER_NAMES[lo]} ({sum(PAPER_TABLE2[hi])} vs {sum(PAPER_TABLE2[lo])} of 15)"
                )
                for a in by_row[hi]:
                    for b in by_row[lo]:
                        c = compare(a, b, self.rows)
                        if c is None:
                            continue
                        diff, p = c.difference[0], c.p_value
                        verdict = (
                            "supported"
                            if diff > 0 and p < CLAIM_ALPHA
                            else "contradicted"
                            if diff < 0 and p < CLAIM_ALPHA
                            else "not resolved"
                        )
                        t.add(paper, a, b, c.shared, fmt_interval(c.difference, 0, 100.0), f"{p:.3g}", verdict)
        return t if t.rows else None

    def failures(self) -> Table | None:
        bad = [r for r in self.rows if r.status != "ok"]
        if not bad:
            return None
        t = Table("Failed runs (crashes, not navigation failures)", ["agent", "scenario", "seed", "error"])
        for r in bad:
            t.add(r.agent, r.scenario, r.seed, (r.error or "")[:200])
        return t
