"""The Atari report's text: one markdown section per part of the thesis it reproduces, each
reading its tables from `tables.AtariTables` by name (and writing them as CSV beside the
README), drawing its figures through `figures`."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mbpaac.config import is_ddm_bonus
from mbpaac.report import metrics as M
from mbpaac.report.atari import figures as F
from mbpaac.report.atari.tables import (UNDEFINED, AtariTables, cores_of, quiet, threads_of,
                                        same_machine, windows)
from mbpaac.report.common import md_table, variant_with, write_table


def _runs_section(t: AtariTables, out: Path) -> list[str]:
    """The run listing and where each run trained (compute.csv)."""
    text: list[str] = []
    text += ["## Runs", "", md_table(t.listing), ""]
    cut = _cut_by_resumes(t.done)
    if cut:
        text += [f"Runs whose resumes cut more than {CUT_FLAG:.0%} of their episodes (the "
                 "envs restart from a reset at each resume, so the episodes in progress at the "
                 "checkpoint never end, and the returns lean towards short episodes): "
                 + ", ".join(cut) + ".", ""]
    compute = t.compute
    if compute is not None:
        write_table(compute, out / "compute.csv")
        text += ["Where each run trained and for how long, from its log windows (training "
                 "and periodic evaluations; the final evaluation not included). CPU columns "
                 "are the mean share of all the machine's cores used by the run itself and "
                 "by everything else in the same windows (other processes and, on a VM, "
                 "the CPU time its host stole; `perf/steal_percent` gives that part apart); "
                 "`quiet` = no window where "
                 "others used more than the cores the run's threads left free and a fifth "
                 "of one core (runs from before "
                 "that was logged: not logged). A run that was not quiet trained slower "
                 "than it would alone; its learning is unaffected. `ddm_dtype`: the "
                 "precision of the DDM's convolutions (`ddm_precision=auto` is bf16 where "
                 "the CPU or GPU has it, fp32 elsewhere; latent projection, TPM and "
                 "bonuses are fp32 either way).", "",
                 md_table(compute), ""]
    return text


CUT_FLAG = 0.01  # a run whose resumes cut more than this share of its episodes is flagged


def _cut_by_resumes(done: pd.DataFrame) -> list[str]:
    """'run (k of n episodes cut)' for each COMPLETED run whose resumes cut more than
    CUT_FLAG of its episodes (res.episodes_cut: runs recorded before it was kept have none)."""
    if "res.episodes_cut" not in done:
        return []
    out = []
    for _, r in done.iterrows():
        cut, n = r.get("res.episodes_cut"), r.get("res.episodes")
        if pd.notna(cut) and pd.notna(n) and cut > CUT_FLAG * max(cut + n, 1):
            out.append(f"{r['run']} ({int(cut):,} of {int(cut + n):,} episodes cut)")
    return out


def _curves_section(t: AtariTables, out: Path) -> list[str]:
    """Figs. 6.6 and 6.9: learning curves."""
    window = t.window
    text: list[str] = []
    fig = F.learning_curves(t.points, t.done, t.games, t.variants, window, out, t.study.title,
                            t.provisional)
    if fig:
        text += ["## Learning curves (Figs. 6.6, 6.9)", "",
                 f"Moving average of the raw episode return over {window} episodes; mean over "
                 "seeds; band = a 95% Student t interval of that mean where a game has 3 seeds "
                 "or more, the min..max where it has 2 (a range: a t interval on one degree of "
                 "freedom spans 12.7 standard errors), none for 1 (the legend gives each "
                 "variant's seeds a game); dotted = the thesis's random score; dashed = a run not "
                 "COMPLETED yet, as far as it has got (provisional: counted in no table). A "
                 "game with no curve yet has no panel; the title names it.", "",
                 f"![learning curves]({fig})", ""]
    return text


def _auc_section(t: AtariTables, out: Path) -> list[str]:
    """Table 6.1 and Fig. 6.7: AUC ratios to PAAC, with PAAC's own seed noise."""
    text: list[str] = []
    if t.auc:
        table, summary, per_run, seeds = t.auc.shown, t.auc.summary, t.auc.per_run, t.auc.paac_seeds
        write_table(table, out / "auc_ratio_per_game.csv")
        write_table(per_run, out / "auc_per_run.csv")
        write_table(t.auc.runs.set_index(["game", "variant", "seed"]), out / "auc_runs.csv")
        write_table(summary, out / "table_6_1_auc.csv")
        text += ["## Table 6.1: AUC / PAAC AUC", "",
                 "AUC of each reward curve over steps (trapezoid) on the steps every run of "
                 "its game covers; per game, the mean AUC of a bonus's runs over PAAC's (Fig. "
                 "6.7: \"the average over two agents per category\"). This table uses the "
                 "random-score-shifted curves (return - random score), which keep the ratio "
                 "meaningful for negative returns (Pong); each run's AUC is in auc_runs.csv, "
                 "and each seed's ratio to the PAAC run of its seed (both ratios) in "
                 "auc_per_run.csv. The thesis's values sit beside ours. An average row is "
                 "the mean of the games' ratios with a 95% delta-method t interval over seeds "
                 "(each mean's coefficient of variation, Satterthwaite's degrees of freedom), "
                 f"from {M.RUNS_FOR_INTERVAL} seeds a game on. A game whose PAAC "
                 f"returns are not clearly (2 standard errors) above the random score gets "
                 f"\"{UNDEFINED}\": its ratio would divide by noise; an average over fewer "
                 "than two games is n/a.", "",
                 md_table(summary), "", "Per game:", "", md_table(table), ""]
        if not seeds.empty:
            write_table(seeds.set_index(["game", "seed"]), out / "auc_paac_seeds.csv")
            text += ["PAAC against itself: the same ratio between two seeds of PAAC (no "
                     "bonus), "
                     + ", ".join(f"{r.game} seed {r.seed} / seed {r.vs_seed} "
                                 f"{r.auc_ratio_random_shifted:.3f}"
                                 for r in seeds.itertuples())
                     + " (auc_paac_seeds.csv): how far one run's ratio strays. The yardstick "
                     "of an average row is its own interval, which shrinks with the seeds and "
                     "games it averages.", ""]
        F.auc_figure(table, t.measurements, out / "fig_6_7_auc.png")
        text += ["Fig. 6.7: bars are the ratios of the mean AUCs (the table), whiskers their "
                 "95% interval (Welch on the runs' log AUCs, as the claims' measurements) where "
                 "a game has two runs a side or more; a hatched bar has one run a side and no "
                 "interval.", "",
                 "![AUC bars](fig_6_7_auc.png)", ""]
    return text


def _scores_section(t: AtariTables, out: Path) -> list[str]:
    """Table 6.2: final scores (the table: table_6_2_scores.csv, always written)."""
    scores = t.scores
    return ["## Table 6.2: final scores", "",
            "Mean raw return of each run's final evaluation (stochastic policy, no-op starts); "
            "'best' is the best seed, as the thesis reports, beside the mean over seeds with a "
            "95% t-interval.", "", md_table(scores), ""]


def _aggregate_section(t: AtariTables, out: Path) -> list[str]:
    """Aggregates across games and runs (Agarwal et al. 2021)."""
    text: list[str] = []
    agg = t.aggregates
    if agg is not None:
        table, poi, norm, left_out = agg.table, agg.improvement, agg.normalised, agg.left_out
        write_table(table, out / "aggregate.csv")
        text += ["## Aggregates across games and runs (Agarwal et al. 2021)", "",
                 "The field's aggregates, which the thesis does not report. IQM (mean of the "
                 "middle 50% of runs), median and mean of PAAC-normalised final scores, "
                 "(score - random) / (PAAC - random), pooled over games and runs, each with a "
                 "95% stratified bootstrap interval (each game's runs resampled on their own; "
                 f"scipy, seed 0) where every game has {M.BOOTSTRAP_MIN_RUNS} runs: under that "
                 "the percentile bootstrap covers far less than 95% (75-85% at 3 runs a "
                 "game, tests/test_stats.py), so no interval is given. An aggregate over fewer "
                 "than two games or runs is n/a. "
                 "A game enters only where every PAAC run's final evaluation lies clearly "
                 "(2 standard errors over its episodes) above the random score, as Table "
                 "6.1's guard: elsewhere PAAC - random is noise and the score divides by it.",
                 ""]
        if left_out:
            text += [f"Left out (a PAAC run's final evaluation within noise of random): "
                     f"{', '.join(left_out)}.", ""]
        text += [md_table(table) if len(table) else "No game passes the guard.", ""]
        if poi is not None:
            write_table(poi, out / "probability_of_improvement.csv")
            text += ["Probability of improvement over PAAC: the chance that a run of the bonus "
                     "scores higher than a run of PAAC on the same game (ties count half), "
                     "averaged over games, with a 95% stratified bootstrap interval; 0.5 = no "
                     "difference. Needs two runs of each side, and for the interval "
                     f"{M.BOOTSTRAP_MIN_RUNS} of each side per game (as the aggregates).", "",
                     md_table(poi), ""]
        fig = F.performance_profiles(norm, out)
        if fig:
            text += ["Performance profiles: the fraction of runs whose normalised score "
                     "exceeds tau, band = 95% stratified bootstrap interval (drawn only where "
                     f"every game has {M.BOOTSTRAP_MIN_RUNS} runs).", "",
                     f"![performance profiles]({fig})", ""]
    return text


def _ddm_section(t: AtariTables, out: Path) -> list[str]:
    """Fig. 6.8: the DDM's training losses."""
    text: list[str] = []
    fig = F.ddm_losses(t.points, t.done, out)
    if fig:
        text += ["## DDM training losses (Fig. 6.8)", "", f"![DDM losses]({fig})", ""]
    return text


def _reconstructions_section(t: AtariTables, out: Path) -> list[str]:
    """Figs. 6.1-6.5: reconstructions, Breakout's objects, predictions."""
    text: list[str] = []
    rec, pred = F.samples(t.done, out, at=t.sample_steps)
    if rec:
        text += ["## Reconstructions (Figs. 6.1, 6.2)", "", f"![reconstructions]({rec})", ""]
        objects = t.objects
        if objects is not None:
            write_table(objects, out / "breakout_objects.csv")
            text += ["Breakout's moving objects in the reconstructions (section 6.1: paddle by "
                     "200k steps, ball only after ~1.9M): contrast = (recon on the object - recon "
                     "on the background) / (the same in the frame), 8 frames per sample; 1 = as "
                     "sharp as the frame, 0 = invisible, — = no object in view.", "",
                     md_table(objects.reset_index("run")), ""]
        text += ["## DDM predictions (Figs. 6.3-6.5)", "", f"![predictions]({pred})", ""]
    return text


def _timing_section(t: AtariTables, out: Path) -> list[str]:
    """Figs. 6.10, 6.11: steps/s, slowdowns, phases, and whether the machine was quiet."""
    done, points, thesis = t.done, t.points, t.thesis
    text: list[str] = []
    timing = t.timing
    if timing is not None:
        fig = F.timing_figure(timing, points, done, t.variants, out)
        write_table(timing, out / "timing.csv")
        text += ["## Timing (Figs. 6.10, 6.11)", ""]
        if "slowdown_vs_PAAC" in timing:
            paac, slow = variant_with(done, "none"), timing["slowdown_vs_PAAC"]
            ddm = sorted(set(done.loc[done["cfg.bonus"].map(is_ddm_bonus), "variant"]))
            others = slow[slow.index.isin(ddm)].dropna()
            if len(others):
                ref = (f" (thesis, GTX 980: {thesis['slowdown_mean']}x)"
                       if "slowdown_mean" in thesis else "")
                text += [f"Mean slowdown of MB-PAAC ({', '.join(others.index)}) vs PAAC here: "
                         f"{others.mean():.2f}x{ref}.", ""]
            rest = slow.drop([paac, *ddm], errors="ignore").dropna()
            if len(rest):
                text += ["Other bonuses vs PAAC here: " + ", ".join(
                    f"{v} {x:.2f}x" for v, x in rest.items()) + ".", ""]
            where = timing.loc[paac, "machine"]
            if ";" in where:
                text += [f"No slowdowns: PAAC's runs trained on several machines ({where}), "
                         "and a ratio of two CPUs' rates says nothing of the bonus.", ""]
            elif slow.isna().any():
                text += [f"No slowdown for {', '.join(slow.index[slow.isna()])}: not run on "
                         f"PAAC's machine ({where}) alone, and a ratio of two CPUs' rates says "
                         "nothing of the bonus (see `machine`).", ""]
            du, dl = variant_with(done, "du"), variant_with(done, "dl")
            if {du, dl} <= set(timing.index) and same_machine(timing.loc[du, "machine"],
                                                                timing.loc[dl, "machine"]):
                ratio = timing.loc[dl, "steps_per_s"] / timing.loc[du, "steps_per_s"]
                ref = f" (thesis: {thesis['du_vs_dl']})" if "du_vs_dl" in thesis else ""
                text += [f"DU / DL wall time here: {ratio:.3f}{ref}.", ""]
        cores = cores_of(done) or 1
        verdicts = {r["name"]: quiet(windows(points, r["dir"]), cores, threads_of(r, cores))
                    for _, r in done.iterrows()}
        loud = [f"{n} ({v})" for n, v in verdicts.items() if v.startswith("no:")]
        unknown = [n for n, v in verdicts.items() if v.startswith("not logged")]
        text += [("Quiet machine? `cpu_percent` is each run's own CPU use in its measured windows "
                 f"(mean; `cpu_percent_min`: its lowest window), out of {100 * cores}% (all "
                 "cores); the `quiet` column of the compute table under Runs says whether other "
                 "processes ran beside it. "
                 + (f"Not quiet (its rate is understated): {'; '.join(loud)}. " if loud else "")
                 + (f"Not logged (runs from before that was): {', '.join(unknown)}. "
                    if unknown else "")
                 + ("Every run had the machine to itself." if not loud and not unknown else "")).rstrip(),
                 ""]
        text += ["Steps/s (total steps over total time)" + (" and the share of wall time per "
                 "phase (`_%` columns: policy forward, env step, bonus, PAAC update, replay + "
                 "DDM training, logging)" if any(c.endswith("_%") for c in timing) else "")
                 + " are taken over the log windows after start-up and after the DDM's warm-up.",
                 "",
                 md_table(timing), "", f"![timing]({fig})", ""]
    return text


SECTIONS = [("runs", _runs_section), ("curves", _curves_section), ("auc", _auc_section),
            ("scores", _scores_section), ("aggregate", _aggregate_section),
            ("ddm", _ddm_section), ("reconstructions", _reconstructions_section),
            ("timing", _timing_section)]


def _agent_section(study, scale, runs, out) -> list[str]:
    """Each game's best run, as a person sees it: the filmstrip `mbpaac study agent` made."""
    import shutil

    from mbpaac.report.load import AGENT_FILMSTRIP, best_runs

    text = ["## The agent (best run per game)", ""]
    for game, row in best_runs(runs).items():
        strip = Path(row["dir"]) / AGENT_FILMSTRIP
        head = (f"{game}: {row['run']} (final evaluation {row['res.eval_mean']:.1f}); replay it "
                f"with `mbpaac play {row['dir']} --video {row['run']}.mp4`.")
        if strip.exists():
            name = f"agent_{game}.png"
            shutil.copyfile(strip, out / name)
            text += [head + " One episode of its policy, sampled actions, seed 0, 8 screens "
                     "from start to end:", "", f"![{game} agent]({name})", ""]
        else:
            text += [head + f" No filmstrip yet: `make report-{study.name.replace('_', '-')} "
                     f"SCALE={scale}` films it when the run's policy.pt is present.", ""]
    return text if len(text) > 2 else text + ["No COMPLETED run with a final evaluation.", ""]


def _claims_section(t: AtariTables, out: Path, table: pd.DataFrame | None = None) -> list[str]:
    from mbpaac.report import claims as C
    from mbpaac.report import power as P

    register, ev = t.claims, t.evidence()
    table = C.check(register, ev) if table is None else table
    write_table(table.set_index("claim"), out / "claims.csv")
    plan = P.table(P.plan(register, ev))
    write_table(plan, out / "power.csv")
    table = table.assign(power=[_power_line(plan, c) for c in table["claim"]])
    design = t.study.data.get("design", {})
    text = ["## The thesis's claims, checked", "",
            "Each claim of the study's register (its `[[claims]]`), as the thesis states it: "
            "its source, the sentence, and the quantity as the thesis computes it. Verdicts "
            "(docs/statistics.md): "
            f"**{C.SUPPORTED}** (the 95% interval over seeds lies on the thesis's side), "
            f"**{C.CONTRADICTED}** (it lies on the other side), **{C.SIZE_EXCLUDED}** (it spans "
            f"parity but excludes the thesis's own effect), **{C.UNTESTABLE}** (and why). Seeds "
            "are the unit: a claim rests on runs, and one run is not testable whatever its "
            "episodes or samples say. Each verdict names its test, its runs a side (n) and the "
            "thesis's row it is held to. An AUC ratio is the ratio of the mean AUCs "
            "(trapezoid, return - random score) of a bonus's runs and PAAC's per game, averaged "
            "over games, with a delta-method t interval (one game: Welch on the runs' log "
            "AUCs); a game whose PAAC is at random level has no ratio, so a row that averages "
            "it is not testable. A final-score gap is a Welch t interval over seeds, and beats "
            "random or the paddle's first step a one-sample t over runs: on skewed runs (spreads "
            "3x apart, or one skewed side) these cover under 93% of a nominal 95% "
            "(tests/test_stats.py pins it; docs/statistics.md has the numbers), so read those "
            "verdicts as weaker than 95%. An object "
            f"counts as reconstructed once its contrast exceeds {C.VISIBLE} "
            "(breakout_objects.csv).", ""]
    if design:
        text += [f"Pairing: {'paired' if design['paired'] else 'unpaired'} "
                 f"({' '.join(design['reason'].split())}). The other interval is printed beside "
                 "the primary one, and a claim whose two intervals give different verdicts is "
                 "not decided.", ""]
    else:
        text += ["Pairing: none; every comparison here is of the two sides' runs unpaired "
                 "(Welch over seeds).", ""]
    text += ["The register:", ""]
    text += [f"- **{c['id']}** ({c['source']}): \"{c['quote']}\" Quantity: {c['quantity']}."
             for c in register]
    text += ["", "The power column: the runs a side that would give 80% power at alpha 0.05 "
             "for the thesis's own effect, from the spread of these runs (noncentral t on "
             "Satterthwaite's degrees of freedom, in the units of the claim's test), the range "
             "that the spread's own uncertainty gives (80% chi-square interval of a standard "
             "deviation), and the runs to add (power.csv; `mbpaac study plan` adds their hours "
             "on the machine it runs on). A claim over single runs has none.", "",
             md_table(table.drop(columns=["id"]).set_index("claim")), "",
             "Verdicts: " + (C.verdict_counts(table) or "none (no COMPLETED run to check)") + ".",
             ""]
    text += _looks_section(t)
    if any(c["check"] in ("raises_average", "leads_on_auc", "mixed_per_game") for c in register):
        m = t.measurements
        if not m.empty:
            write_table(m.set_index(["game", "variant"]), out / "auc_ratio_measurements.csv")
            shown = m.assign(**{
                "unpaired 95% CI": [f"[{a:.3f}, {b:.3f}]" if np.isfinite(a) else "-"
                                    for a, b in zip(m["unpaired_low"], m["unpaired_high"])],
                "paired 95% CI": [f"[{a:.3f}, {b:.3f}]" if np.isfinite(a) else "-"
                                  for a, b in zip(m["paired_low"], m["paired_high"])]})
            text += ["Measurements, not verdicts: each game's AUC ratio (the thesis gives none; "
                     "Fig. 6.7 draws bars without numbers), with the unpaired interval "
                     "(Welch on the runs' log AUCs) and the seed-paired one (t on the seeds' "
                     "log ratios) (auc_ratio_measurements.csv).", "",
                     md_table(shown.assign(runs_a_side=shown["runs_a_side"].astype(str))[
                         ["game", "variant", "runs_a_side", "ratio", "unpaired 95% CI",
                          "paired 95% CI"]].set_index("game"), "{:.3f}"), ""]
    return text


def _design(t: AtariTables) -> tuple[Path | None, dict | None]:
    """(decide.json beside the runs, its design; None where unreadable), or (None, None)."""
    import json

    dirs = t.runs["dir"].dropna()
    path = Path(dirs.iloc[0]).parent / "decide.json" if len(dirs) else None
    if path is None or not path.exists():
        return None, None
    try:
        made = json.loads(path.read_text())
        made["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        return path, None
    return path, made


def planned(t: AtariTables, table: pd.DataFrame | None) -> pd.DataFrame | None:
    """The claims table with each claim under a design of planned looks (`study decide`)
    given the design's verdict, not a fresh 95% one: the last look's verdict at its level,
    or 'open' while no look is taken. A 95% interval read at every new seed is the repeated
    look the design exists to prevent; the evidence column keeps the 95% numbers (the planned
    looks' table beside it gives the last look's own evidence, at the look's level)."""
    path, made = _design(t)
    if table is None or made is None:
        return table
    table = table.copy()
    for i, row in table.iterrows():
        c = made.get("claims", {}).get(row["claim"])
        if not c or not c.get("looks"):
            continue
        looks, history = c["looks"], c.get("history", [])
        if history:
            h = history[-1]
            table.at[i, "verdict"] = (f"{h['verdict']} (look {max(h['looks']) + 1} of "
                                      f"{len(looks)}, {h['confidence']:.2%} interval; "
                                      f"{c.get('state', 'open')})")
        else:
            table.at[i, "verdict"] = (f"open: planned looks at {', '.join(map(str, looks))} "
                                      "a side, none taken yet")
    return table


def _looks_section(t: AtariTables) -> list[str]:
    """The planned looks of `mbpaac study decide` (its decide.json beside the runs), if any:
    the design and every look taken, so a verdict says how it was reached."""
    path, made = _design(t)
    if path is None:
        return []
    if made is None:
        return [f"Planned looks: {path.name} is unreadable (not shown).", ""]
    settings = made["settings"]
    rows = []
    for claim, c in made.get("claims", {}).items():
        history = c.get("history", [])
        taken = "; ".join(f"look {', '.join(str(k + 1) for k in h['looks'])} at {h['n']} a side "
                          f"({h['confidence']:.4%}): {h['verdict']}" for h in history)
        rows.append({"claim": claim, "state": c.get("state", "-"),
                     "n_max": c.get("n_max", "-"),
                     "looks (runs a side)": ", ".join(map(str, c.get("looks", []))) or "-",
                     "looks taken": taken or "none yet",
                     # the claims table's evidence is at 95%; this is the interval the verdict read
                     "last look's evidence": history[-1]["evidence"] if history else "-"})
    if not rows:
        return []
    return [f"Planned looks (`mbpaac study decide`, {path.name}, made {made.get('made', '?')}): "
            f"at most {settings['looks']} looks a claim, alpha {settings['alpha']} spent by "
            f"{settings['spending']}, each look's intervals at 1 minus its share (a claim decided "
            "at a look stops there; the chance of any wrong decision over the looks stays "
            "under alpha).", "", md_table(pd.DataFrame(rows).set_index("claim")), ""]


def _power_line(plan: pd.DataFrame, claim: str) -> str:
    """'n = 4 a side (2..31) for +0.111; add Seaquest: DU +1, PAAC +1' for a planned claim."""
    if claim not in plan.index:  # claims on single runs, or with no thesis size to plan for
        return "no plan: the thesis gives no size for it, or it rests on single runs"
    r = plan.loc[claim]
    if r["seeds_a_side"] == "-":
        return r["note"] or "-"
    if r["seeds_a_side"] == "inf":
        return "no budget decides it: " + r["note"] if r["note"] else "no budget decides it"
    effect = f" for {r['effect']}" if r["effect"] != "-" else ""
    have = f"; {r['runs_now']} now"
    add = f"; add {r['runs_to_add']}" if r["runs_to_add"] != "-" else "; enough runs already"
    return f"n = {r['seeds_a_side']} a side ({r['seeds_range']}){effect}{have}{add}"
