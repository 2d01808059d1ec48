"""Atari study reports: the thesis's tables and figures from the runs under results/.

Sections appear where the study's runs carry the data: learning curves (Figs. 6.6, 6.9),
AUC ratios against PAAC (Table 6.1, Fig. 6.7), final scores (Table 6.2) with an IQM
aggregate, DDM losses (Fig. 6.8), reconstructions (Figs. 6.1, 6.2), predictions
(Figs. 6.3-6.5) and timing (Figs. 6.10, 6.11).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from mbpaac import rates  # noqa: E402
from mbpaac.config import PHASES, RANDOM_SCORES, is_ddm_bonus  # noqa: E402
from mbpaac.report import metrics as M  # noqa: E402
from mbpaac.report.common import header, machine, md_table, variant_with, write_table  # noqa: E402
from mbpaac.report.load import Metrics  # noqa: E402



def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _variant(row: pd.Series, axes: list[str]) -> str:
    parts = [str(row[f"axis.{a}"]) for a in axes if a not in ("game", "seed")
             and row[f"axis.{a}"]]  # an empty label is an axis's default value
    return "-".join(parts) or "run"


def _curve(points, run_dir: str, window: int):
    r = points.series(run_dir, "episode/return")
    if r.empty:
        return None
    return M.moving_average(r.index.to_numpy(), r.to_numpy(), window)


def _fmt_ci(m, lo, hi) -> str:
    if np.isnan(m):
        return "missing"
    return f"{m:.1f}" if np.isnan(lo) else f"{m:.1f} [{lo:.1f}, {hi:.1f}]"


def _learning_curves(points, done, games, variants, window, out, title) -> str | None:
    if done.empty:
        return None
    fig, axes = plt.subplots(1, len(games), figsize=(max(6.0, 4.2 * len(games)), 3.6), squeeze=False)
    for ax, game in zip(axes[0], games):
        for v in variants:
            rows = done[(done["game"] == game) & (done["variant"] == v)]
            curves = [c for c in (_curve(points, d, window) for d in rows["dir"]) if c is not None]
            if not curves:
                continue
            hi = min(c[0].max() for c in curves)
            grid = np.linspace(0, hi, 200)
            ys = np.stack([M.on_grid(s, y, grid) for s, y in curves])
            lo, hi, band = M.curve_band(ys)
            # each game its own legend: a variant's seeds (and so its band) differ by game
            line, = ax.plot(grid, ys.mean(0), label=f"{v} ({len(ys)} seeds, band {band})"
                            if len(ys) > 1 else f"{v} (1 seed)", lw=1.3)
            if len(ys) > 1:
                ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.2)
        if game in RANDOM_SCORES:
            ax.axhline(RANDOM_SCORES[game], color="grey", ls=":", lw=1, label="random (thesis)")
        ax.set_title(game)
        ax.set_xlabel("agent steps")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel(f"raw return (moving avg, {window} ep.)")
    fig.suptitle(title)
    _save(fig, out / "fig_learning_curves.png")
    return "fig_learning_curves.png"


UNDEFINED = "undefined (PAAC at random level)"


def _paac_above_random(points, run_dir: str, game: str) -> bool:
    """The guard of every normalised AUC: PAAC's episode returns over its run must lie
    clearly (2 standard errors) above the random score, or the ratio divides by noise."""
    r = points.series(run_dir, "episode/return")
    return M.clearly_above(r.to_numpy(), RANDOM_SCORES.get(game, 0.0)) if len(r) else False


def _paac_seed_ratios(points, done, games, window) -> pd.DataFrame:
    """The AUC ratio's yardstick of seed noise: each further PAAC seed's random-shifted AUC
    over the first seed's, per game (one row per pair; empty with one PAAC seed a game)."""
    rows, paac = [], variant_with(done, "none")
    for game in games:
        base = done[(done["game"] == game) & (done["variant"] == paac)].sort_values("seed")
        if len(base) < 2 or not _paac_above_random(points, base["dir"].iloc[0], game):
            continue
        b = _curve(points, base["dir"].iloc[0], window)
        for _, r in base.iloc[1:].iterrows():
            c = _curve(points, r["dir"], window)
            if b is not None and c is not None:
                rows.append({"game": game, "seed": r["seed"], "vs_seed": base["seed"].iloc[0],
                             "auc_ratio_random_shifted": M.normalised_auc(
                                 *c, *b, shift=RANDOM_SCORES.get(game, 0.0))})
    return pd.DataFrame(rows, columns=["game", "seed", "vs_seed", "auc_ratio_random_shifted"])


def _average_row(by_game: dict[str, np.ndarray], of: int) -> str:
    """A Table 6.1 average row: the mean over games of each game's mean ratio (by_game: game
    -> per-seed ratios, the defined games only), its 95% t interval over seeds (Satterthwaite's
    degrees of freedom over games, as the claims') and standard error, and how many of the `of`
    games it averages: the thesis's row averages them all. Under two games it is no average."""
    if len(by_game) < 2:
        return f"n/a ({len(by_game)} game{'s' * (len(by_game) != 1)})"
    d, lo, hi, n = M.difference_with_ci(by_game)
    notes = [f"{len(by_game)} of {of} games"] if len(by_game) < of else []
    if n >= M.RUNS_FOR_INTERVAL:
        notes.insert(0, f"SE {M.standard_error(by_game):.2g}")
        return f"{d:.3g} [{lo:.3g}, {hi:.3g}] ({'; '.join(notes)})"
    thin = [g for g, k in M.runs_per_task(by_game).items() if k == n]
    where = "a game" if len(thin) == len(by_game) else f"on {', '.join(thin)}"
    notes.append(f"{n} run{'s' * (n != 1)} {where}: no interval")
    return f"{d:.3g} ({'; '.join(notes)})"


def _auc_tables(points, done, games, variants, window, thesis) -> tuple[pd.DataFrame, ...] | None:
    """Per game and variant: mean over seeds of AUC / AUC(PAAC, same game and seed); a game
    whose PAAC runs are not clearly above random gets no ratio (UNDEFINED). Returns the shown
    table, the summary, the per-run ratios and the PAAC seed-vs-seed ratios."""
    paac = variant_with(done, "none")
    if paac not in variants:
        return None
    rows = []
    for game in games:
        base = done[(done["game"] == game) & (done["variant"] == paac)].set_index("seed")
        guard = {seed: _paac_above_random(points, d, game) for seed, d in base["dir"].items()}
        for v in variants:
            if v == paac:
                continue
            for _, r in done[(done["game"] == game) & (done["variant"] == v)].iterrows():
                if r["seed"] not in base.index:
                    continue
                c, b = _curve(points, r["dir"], window), _curve(points, base.loc[r["seed"], "dir"], window)
                if c is None or b is None:
                    continue
                ok = guard[r["seed"]]
                rows.append({"game": game, "variant": v, "seed": r["seed"],
                             "paac_above_random": ok,
                             "auc_ratio": M.normalised_auc(*c, *b) if ok else np.nan,
                             "auc_ratio_random_shifted": M.normalised_auc(
                                 *c, *b, shift=RANDOM_SCORES.get(game, 0.0)) if ok else np.nan})
    cols = [v for v in variants if v != paac]
    if not rows:
        return None
    per = pd.DataFrame(rows)
    table = per.pivot_table(index="game", columns="variant", values="auc_ratio_random_shifted",
                            aggfunc="mean", dropna=False).reindex(index=games, columns=cols)
    table.index.name = "game"
    defined = per.groupby("game")["paac_above_random"].all()
    shown = table.astype(object)
    for g in games:
        if g in defined and not defined[g]:  # one PAAC seed at random level: no ratio
            table.loc[g] = np.nan
            shown.loc[g] = UNDEFINED
    summary = pd.DataFrame(index=["all games", "without MontezumaRevenge"], columns=[])

    def across(v: str, over: list[str]) -> str:
        kept = [g for g in over if pd.notna(table.loc[g, v])]
        return _average_row({g: per.loc[(per["game"] == g) & (per["variant"] == v),
                                        "auc_ratio_random_shifted"].to_numpy(float)
                             for g in kept}, len(over))

    for v in cols:
        summary[f"{v} (ours)"] = [across(v, games),
                                  across(v, [g for g in games if g != "MontezumaRevenge"])]
        ref = thesis.get("auc_ratio", {})
        summary[f"{v} (thesis)"] = [ref.get("all_games", {}).get(v, np.nan),
                                    ref.get("without_montezuma", {}).get(v, np.nan)]
    summary.index.name = "games"
    return (shown, summary, per.set_index(["game", "variant", "seed"]),
            _paac_seed_ratios(points, done, games, window))


def _scores(done, runs, games, variants, thesis) -> pd.DataFrame:
    ref = thesis.get("final_score", {})
    out = pd.DataFrame(index=pd.Index(games, name="game"))
    if ref:
        out["Random (thesis)"] = [ref.get(g, {}).get("Random", np.nan) for g in games]
    for v in variants:
        best, ci = [], []
        for g in games:
            x = done[(done["game"] == g) & (done["variant"] == v)]["res.eval_mean"].dropna()
            expected = ((runs["game"] == g) & (runs["variant"] == v)).sum()
            best.append(x.max() if len(x) else np.nan)
            ci.append(_fmt_ci(*M.mean_with_ci(x.to_numpy())) + (  # say why a cell has no CI
                f" ({len(x)}/{expected} runs)" if len(x) < expected else
                " (1 run)" if len(x) == 1 else ""))
        out[f"{v} best"] = best
        out[f"{v} mean [95% CI]"] = ci
        if ref:
            out[f"{v} (thesis)"] = [ref.get(g, {}).get(v, np.nan) for g in games]
    return out


def _final_scores(done, games, v) -> dict[str, np.ndarray]:
    """game -> (runs,) raw final evaluation means of variant v."""
    out = {}
    for g in games:
        x = done[(done["game"] == g) & (done["variant"] == v)]["res.eval_mean"].dropna()
        if len(x):
            out[g] = x.to_numpy(float)
    return out


def _eval_returns(done) -> dict[str, np.ndarray]:
    """run name -> the episode returns of its final evaluation (empty where none is stored)."""
    out = {}
    for _, r in done.iterrows():
        try:
            res = json.loads((Path(r["dir"]) / "run.json").read_text()).get("result") or {}
        except (OSError, ValueError):
            continue
        out[r["name"]] = np.asarray(res.get("eval_returns") or [], float)
    return out


def _normalisable(done, games, paac: str) -> list[str]:
    """The guard of every PAAC-normalised score, as Table 6.1's of every AUC ratio: the games
    where each PAAC run's final evaluation lies clearly (2 standard errors over its episodes)
    above the random score. Elsewhere (PAAC - random) is noise and the score divides by it."""
    returns = _eval_returns(done)
    ok = []
    for g in games:
        names = done[(done["game"] == g) & (done["variant"] == paac)]["name"]
        if len(names) and all(M.clearly_above(returns.get(n, np.array([])),
                                              RANDOM_SCORES.get(g, 0.0)) for n in names):
            ok.append(g)
    return ok


def _normalised(done, games, v, paac: str) -> dict[str, np.ndarray]:
    """game -> (runs,) PAAC-normalised final scores (score - random) / (PAAC - random), with
    `paac` the baseline variant's label; `games` only those that pass `_normalisable`."""
    out = {}
    for g, x in _final_scores(done, games, v).items():
        base = done[(done["game"] == g) & (done["variant"] == paac)]["res.eval_mean"].mean()
        vals = [M.normalised_score(s, RANDOM_SCORES.get(g, 0.0), base) for s in x]
        vals = [s for s in vals if np.isfinite(s)]
        if vals:
            out[g] = np.array(vals)
    return out


def _aggregate_row(v: str, scores: dict[str, np.ndarray], seed: int) -> dict:
    """IQM, median and mean of one variant's normalised scores, each with its interval."""
    n_runs = sum(len(s) for s in scores.values())
    row = {"variant": v, "games": len(scores), "runs": n_runs}
    for name in M.AGGREGATES:
        if len(scores) < 2 or n_runs < 2:  # an aggregate of one is no aggregate
            row[name] = (f"n/a ({len(scores)} game{'s' * (len(scores) != 1)}, "
                         f"{n_runs} run{'s' * (n_runs != 1)})")
            continue
        m, lo, hi = M.aggregate_with_ci(scores, name, seed=seed)
        fewest = min(len(x) for x in scores.values())
        row[name] = (f"{m:.3f} [{lo:.3f}, {hi:.3f}]" if np.isfinite(lo) else f"{m:.3f}" + (
            " (no interval: one run a game)" if n_runs == len(scores) else
            f" (no interval: {fewest} runs a game, the bootstrap covers from "
            f"{M.BOOTSTRAP_MIN_RUNS})"))
    return row


def _improvement_row(v: str, raw: dict, paac_raw: dict, seed: int) -> dict:
    """P(a run of v scores above a run of PAAC on the same game), over the games both ran."""
    both = [g for g in raw if g in paac_raw]
    nx, ny = sum(len(raw[g]) for g in both), sum(len(paac_raw[g]) for g in both)
    if nx < 2 or ny < 2:  # one run against one run is a coin, not a probability
        return {"variant": v, "P(bonus > PAAC)": f"n/a ({nx} vs {ny} runs)", "games": len(both)}
    m, lo, hi = M.probability_of_improvement({g: raw[g] for g in both},
                                             {g: paac_raw[g] for g in both}, seed=seed)
    fewest = min(len(d[g]) for g in both for d in (raw, paac_raw))
    interval = f" [{lo:.2f}, {hi:.2f}]"  # from BOOTSTRAP_MIN_RUNS a side per game
    if fewest < M.BOOTSTRAP_MIN_RUNS:  # say which side is that thin, and where
        sides = {name: [g for g in both if len(d[g]) == fewest]
                 for name, d in ((v, raw), ("PAAC", paac_raw))}
        where = {}  # the games' text -> the sides thin there
        for name, gs in sides.items():
            if gs:
                where.setdefault("every game" if len(gs) == len(both) else ", ".join(gs),
                                 []).append(name)
        thin = [f"{' and '.join(names)} on {games}" for games, names in where.items()]
        interval = (f" (no interval: {fewest} run{'s' * (fewest != 1)} of {'; '.join(thin)}; "
                    f"the bootstrap covers from {M.BOOTSTRAP_MIN_RUNS})")
    return {"variant": v, "P(bonus > PAAC)": f"{m:.2f}{interval}", "games": len(both),
            "runs": f"{nx} vs {ny}"}


def _aggregates(done, games, variants, seed=0):
    """(IQM / median / mean of PAAC-normalised scores with stratified bootstrap CIs,
    probability of improvement over PAAC, normalised scores per variant, the games left out
    of the normalised scores) or None."""
    paac = variant_with(done, "none")
    if paac not in variants:
        return None
    rows, poi, norm = [], [], {}
    paac_raw = _final_scores(done, games, paac)
    normalisable = _normalisable(done, games, paac)
    left_out = [g for g in games if g not in normalisable and g in paac_raw]
    for v in variants:
        scores = _normalised(done, normalisable, v, paac)
        if scores:
            norm[v] = scores
            rows.append(_aggregate_row(v, scores, seed))
        raw = _final_scores(done, games, v)
        if v != paac and raw:  # raw scores: no division, so every game counts
            poi.append(_improvement_row(v, raw, paac_raw, seed))
    if not rows and not poi:
        return None
    return (pd.DataFrame(rows, columns=["variant", "games", "runs", *M.AGGREGATES]
                         ).set_index("variant"),
            pd.DataFrame(poi).set_index("variant") if poi else None, norm, left_out)


def _performance_profiles(norm: dict, out: Path, seed=0) -> str | None:
    """Fig.: fraction of runs with PAAC-normalised score > tau, per variant, with a
    stratified bootstrap band (Agarwal et al. 2021, Fig. 5)."""
    runs = {v: sum(map(len, scores.values())) for v, scores in norm.items()}
    if not runs or max(runs.values()) < 2:  # a profile of one run per variant says nothing
        return None
    allx = np.concatenate([x for scores in norm.values() for x in scores.values()])
    taus = np.linspace(min(0.0, allx.min()), max(2.0, allx.max()), 101)
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for v, scores in norm.items():
        frac, lo, hi = M.performance_profile(scores, taus, seed=seed)
        line, = ax.plot(taus, frac, lw=1.3, label=f"{v} ({sum(map(len, scores.values()))} runs)")
        if np.isfinite(lo).all():
            ax.fill_between(taus, lo, hi, color=line.get_color(), alpha=0.15)
    ax.axvline(1.0, color="grey", ls=":", lw=1)
    ax.set_xlabel("PAAC-normalised score tau  (0 = random, 1 = PAAC)")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.legend(fontsize=7)
    _save(fig, out / "fig_performance_profiles.png")
    return "fig_performance_profiles.png"


def _ddm_losses(points, done, out) -> str | None:
    series = []
    for _, r in done.iterrows():
        ae = points.series(r["dir"], "ddm/ae_loss")
        if not ae.empty:
            heads = {}
            for k in points.names(r["dir"]):
                if k.startswith("ddm/tpm_loss_head"):
                    heads[k[len("ddm/tpm_loss_"):]] = points.series(r["dir"], k)
            series.append((r["name"], ae, points.series(r["dir"], "ddm/tpm_loss"), heads))
    if not series:
        return None
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, ae, tpm, heads in series:
        a1.plot(ae.index, ae.values, lw=1, label=name)
        line, = a2.plot(tpm.index, tpm.values, lw=1.2, label=name)
        for h in heads.values():
            a2.plot(h.index, h.values, lw=0.5, alpha=0.4, color=line.get_color())
    a1.set_title("AE loss (eq. 4.1), mean of each DDM round")
    a2.set_title("TPM loss (thin: per bootstrap head; Fig. 6.8)")
    for a in (a1, a2):
        a.set_xlabel("agent steps")
        a.set_yscale("log")
    a2.legend(fontsize=6)
    _save(fig, out / "fig_ddm_losses.png")
    return "fig_ddm_losses.png"


def _samples(done, out, max_runs=6, max_steps=4) -> tuple[str | None, str | None]:
    runs = []
    for _, r in done.iterrows():
        files = sorted((Path(r["dir"]) / "samples").glob("step_*.npz"))
        if files:
            idx = np.unique(np.linspace(0, len(files) - 1, min(max_steps, len(files))).astype(int))
            runs.append((r["name"], [files[i] for i in idx]))
    runs = runs[:max_runs]
    if not runs:
        return None, None
    n_img = 4
    fig, axes = plt.subplots(2 * len(runs), max_steps * n_img // 2, squeeze=False,
                             figsize=(1.3 * max_steps * n_img // 2, 1.45 * 2 * len(runs)))
    for a in axes.ravel():
        a.axis("off")
    for i, (name, files) in enumerate(runs):
        for j, f in enumerate(files):
            s = np.load(f)
            for k in range(min(n_img // 2, len(s["frames"]))):
                col = j * (n_img // 2) + k
                axes[2 * i, col].imshow(s["frames"][k], cmap="gray", vmin=0, vmax=255)
                axes[2 * i + 1, col].imshow(s["recon"][k], cmap="gray", vmin=0, vmax=255)
                if k == 0:
                    axes[2 * i, col].set_title(f"{int(s['step']):,} steps", fontsize=7)
        axes[2 * i, 0].text(-5, 42, f"{name}\nframe", fontsize=6, ha="right", va="center")
        axes[2 * i + 1, 0].text(-5, 42, "recon", fontsize=6, ha="right", va="center")
    fig.suptitle("Frames (upper row) and AE reconstructions (lower row) — Figs. 6.1/6.2", fontsize=9)
    _save(fig, out / "fig_reconstructions.png")
    # predictions: the newest sample of each run, frame + predicted next frame per action
    fig, axes = plt.subplots(len(runs), 1 + max(len(np.load(f[-1])["pred_next"]) for _, f in runs),
                             squeeze=False, figsize=(12, 1.6 * len(runs)))
    for a in axes.ravel():
        a.axis("off")
    for i, (name, files) in enumerate(runs):
        s = np.load(files[-1])
        axes[i, 0].imshow(s["pred_frame"][0], cmap="gray", vmin=0, vmax=255)
        axes[i, 0].set_title(f"{name}\nx_t @ {int(s['step']):,}", fontsize=6)
        for a_idx, img in enumerate(s["pred_next"]):
            axes[i, 1 + a_idx].imshow(img, cmap="gray", vmin=0, vmax=255)
            axes[i, 1 + a_idx].set_title(f"a={a_idx}", fontsize=6)
    fig.suptitle("DDM: predicted next frame for every action (decoded z_t + dz) — Figs. 6.3-6.5",
                 fontsize=9)
    _save(fig, out / "fig_predictions.png")
    return "fig_reconstructions.png", "fig_predictions.png"


def _breakout_objects(done) -> pd.DataFrame | None:
    """Paddle and ball contrast in every reconstruction sample of the Breakout runs."""
    rows = []
    for _, r in done[done["cfg.game"] == "Breakout"].iterrows():
        for f in sorted((Path(r["dir"]) / "samples").glob("step_*.npz")):
            s = np.load(f)
            rows.append({"run": r["name"], "step": int(s["step"]),
                         **{k: M.object_contrast(s["frames"], s["recon"], region)
                            for k, region in M.BREAKOUT_OBJECTS.items()}})
    return pd.DataFrame(rows).set_index(["run", "step"]) if rows else None


def _cores(done) -> int | None:
    for info in done.get("info", pd.Series(dtype=object)).dropna():
        try:
            return json.loads(Path(info).read_text())["provenance"]["cpu_count"]
        except (OSError, ValueError, KeyError):
            continue
    return None


QUIET_OTHERS = 0.10  # share of all cores that other processes may use in a window of a quiet run


def _windows(points, run_dir) -> pd.DataFrame:
    """A run's log windows (index: the step each ends at): steps/s, seconds, its own CPU and
    everything else's on the machine (perf/others_cpu_percent; NaN in runs from before it was
    logged), both in % of one core."""
    sps = points.series(run_dir, "perf/sps")
    w = pd.DataFrame({"sps": sps, "own": points.series(run_dir, "perf/cpu_percent"),
                      "others": points.series(run_dir, "perf/others_cpu_percent")}).reindex(sps.index)
    steps = np.diff(w.index.to_numpy(), prepend=0)  # a resumed window is counted whole
    return w.assign(seconds=steps / w["sps"].to_numpy())


def _quiet(w: pd.DataFrame, cores: int) -> str:
    """Did the run have the machine to itself? From the other processes' CPU in its windows."""
    others = w["others"].dropna()
    if others.empty:
        own = w["own"].dropna()
        return "not logged" + (f" (own CPU, lowest window {own.min() / cores:.0f}%)" if len(own) else "")
    busy = others > QUIET_OTHERS * 100 * cores
    # others' load can be missing from some of a run's windows: say in how many it is
    part = "" if len(others) == len(w) else f" (others logged in {len(others)} of {len(w)} windows)"
    if not busy.any():
        return "yes" + part
    return (f"no: {int(busy.sum())} of {len(others)} windows, others up to "
            f"{others.max() / cores:.0f}% of all cores" + part)


def _provenance(r: pd.Series) -> dict:
    """The provenance a run's info.json records (CPU count, GPU, ...); {} where it has none."""
    try:
        return json.loads(Path(r["info"]).read_text())["provenance"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def _compute(points, done) -> pd.DataFrame | None:
    """Per run: where it ran, how long its training took, and whether the machine was quiet."""
    rows = []
    for _, r in done.iterrows():
        w = _windows(points, r["dir"])
        if w.empty:
            continue
        prov = _provenance(r)
        cores = int(prov.get("cpu_count") or 1)
        seconds = w["seconds"].sum()
        rows.append({"run": r["name"],
                     "machine": machine(Path(r["dir"]), {**prov, "cpu_count": cores}),
                     "device": r.get("res.device", "-"),
                     # auto resolves per machine: runs of one study may differ (docs/fidelity.md)
                     "ddm_dtype": r.get("res.ddm_dtype") if pd.notna(r.get("res.ddm_dtype"))
                     else "-",
                     "train_wall_min": seconds / 60,
                     "steps_per_s": w.index[-1] / seconds if seconds > 0 else np.nan,
                     "own_cpu_%": w["own"].mean() / cores,
                     "others_cpu_%": w["others"].mean() / cores,
                     "quiet": _quiet(w, cores)})
    return pd.DataFrame(rows).set_index("run") if rows else None


def _run_timing(points, r: pd.Series) -> dict | None:
    """One run's steady windows (mbpaac/rates.py): steps/s, its CPU use (mean, lowest) and
    each phase's share of wall time; None for a run with no steady window."""
    cfg = {k: r[f"cfg.{k}"] for k in ("log_every", "ddm_warmup", "bonus")}
    steady = lambda m: rates.steady(points.series(r["dir"], m), cfg)  # noqa: E731
    s = steady("perf/sps")
    if not len(s):
        return None
    c = steady("perf/cpu_percent")
    out = {"sps": rates.steady_sps(s.index, s, cfg), "cpu": c.mean() if len(c) else None,
           "cpu_min": c.min() if len(c) else None, "phases": None}
    # windows hold equal steps but not equal time: weight each window's shares by its
    # duration (1 / its steps/s), as the hmean does for steps/s
    f = {p: steady(f"perf/frac_{p}") for p in PHASES}
    if all(len(f[p]) == len(s) for p in PHASES):
        w = 1.0 / s.to_numpy()
        out["phases"] = {p: float(np.sum(f[p].to_numpy() * w) / w.sum()) for p in PHASES}
    return out


def _same_machine(a: str, b: str) -> bool:
    """Two variants' `machine` cells name one and the same machine (no "; " list of several)."""
    return a == b and ";" not in a


def timing_table(points, done: pd.DataFrame, variants: list[str]) -> pd.DataFrame | None:
    """Figs. 6.10-6.11 as a table, one row per variant: steady steps/s and CPU use (means over
    its runs), its DDM dtypes, each phase's share of wall time (`<phase>_%`) and the
    slowdown against the PAAC variant (`variant_with(done, "none")`), given only where both
    ran on the same one machine: a ratio of rates from two CPUs says nothing of the bonus."""
    rows = []
    for v in variants:
        timed = [(r, t) for _, r in done[done["variant"] == v].iterrows()
                 if (t := _run_timing(points, r)) is not None]
        if not timed:
            continue
        runs = [t for _, t in timed]
        cpu = [t["cpu"] for t in runs if t["cpu"] is not None]
        cpu_min = [t["cpu_min"] for t in runs if t["cpu_min"] is not None]
        phases = [t["phases"] for t in runs if t["phases"]]
        row = {"variant": v, "machine": "; ".join(sorted(
                   {machine(Path(r["dir"]), _provenance(r)) for r, _ in timed})),
               "steps_per_s": np.mean([t["sps"] for t in runs]),
               "cpu_percent": np.mean(cpu) if cpu else np.nan,
               "cpu_percent_min": np.min(cpu_min) if cpu_min else np.nan,
               "ddm_dtype": ", ".join(sorted({str(x) for x in done.loc[
                   done["variant"] == v, "res.ddm_dtype"].dropna()})) or "-"
               if "res.ddm_dtype" in done else "-"}
        if phases:  # share of wall time per phase of the loop
            row.update({f"{p}_%": 100 * np.mean([f[p] for f in phases]) for p in PHASES})
        rows.append(row)
    if not rows:
        return None
    t = pd.DataFrame(rows).set_index("variant")
    paac = variant_with(done, "none")
    if paac in t.index:
        same = t["machine"].map(lambda m: _same_machine(m, t.loc[paac, "machine"]))
        t["slowdown_vs_PAAC"] = (t.loc[paac, "steps_per_s"] / t["steps_per_s"]).where(same)
    return t


def _timing_figure(t: pd.DataFrame, points, done, variants, out: Path) -> str:
    """Throughput, each setting's CPU use over time and where the time goes: one PNG."""
    share = [c for c in t.columns if c.endswith("_%")]
    fig, axes = plt.subplots(1, 3 if share else 2, figsize=(15 if share else 10, 3.4))
    a1, a2 = axes[0], axes[1]
    a1.bar(t.index, t["steps_per_s"], color="tab:blue")
    a1.set_ylabel("agent steps / s")
    a1.set_title("Throughput per setting (Fig. 6.10)")
    for v in variants:
        for d in done[done["variant"] == v]["dir"][:1]:
            c = points.series(d, "perf/cpu_percent")
            a2.plot(c.index, c.values, lw=1, label=v)
    a2.set_title("Process CPU utilisation [%] (Fig. 6.11)")
    a2.set_xlabel("agent steps")
    a2.legend(fontsize=7)
    if share:  # ms of wall time per 1000 agent steps, stacked by phase
        a3, bottom = axes[2], np.zeros(len(t))
        for c in share:
            ms = (t[c].fillna(0) / 100 * 1e6 / t["steps_per_s"]).to_numpy()
            a3.bar(t.index, ms, bottom=bottom, label=c[:-2])
            bottom += ms
        a3.set_ylabel("ms per 1000 agent steps")
        a3.set_title("Where the time goes")
        a3.legend(fontsize=7)
    _save(fig, out / "fig_timing.png")
    return "fig_timing.png"


def _runs_section(r: _Report) -> list[str]:
    """The run listing and where each run trained (compute.csv)."""
    done, points, out = r.done, r.points, r.out
    text: list[str] = []
    text += ["## Runs", "", md_table(r.listing), ""]
    compute = _compute(points, done)
    if compute is not None:
        write_table(compute, out / "compute.csv")
        text += ["Where each run trained and for how long, from its log windows (training "
                 "and periodic evaluations; the final evaluation not included). CPU columns "
                 "are the mean share of all the machine's cores used by the run itself and "
                 "by every other process in the same windows; `quiet` = no window where "
                 f"others used more than {QUIET_OTHERS:.0%} of the cores (runs from before "
                 "that was logged: not logged). A run that was not quiet trained slower "
                 "than it would alone; its learning is unaffected. `ddm_dtype`: the "
                 "precision of the DDM's convolutions (`ddm_precision=auto` is bf16 where "
                 "the CPU or GPU has it, fp32 elsewhere; latent projection, TPM and "
                 "bonuses are fp32 either way).", "",
                 md_table(compute), ""]
    return text


def _curves_section(r: _Report) -> list[str]:
    """Figs. 6.6 and 6.9: learning curves."""
    study, done, games, variants = r.study, r.done, r.games, r.variants
    points, window, out = r.points, r.window, r.out
    text: list[str] = []
    fig = _learning_curves(points, done, games, variants, window, out, study.title)
    if fig:
        text += ["## Learning curves (Figs. 6.6, 6.9)", "",
                 f"Moving average of the raw episode return over {window} episodes; mean over "
                 "seeds; band = a 95% Student t interval of that mean from 3 seeds on, the "
                 "min..max with 2 seeds (a range: a t interval on one degree of freedom spans "
                 "12.7 standard errors; the legend says which); dotted = the thesis's random "
                 "score.", "",
                 f"![learning curves]({fig})", ""]
    return text


def _auc_figure(table: pd.DataFrame, per_run: pd.DataFrame, path: Path) -> None:
    """Fig. 6.7: per game, each bonus's mean AUC ratio over seeds, whiskers at the seeds'
    min..max; a game whose ratio is undefined is labelled so, not left as an empty slot."""
    means = table.apply(pd.to_numeric, errors="coerce")
    runs = per_run["auc_ratio_random_shifted"].groupby(["game", "variant"])
    lo = (means - runs.min().unstack().reindex_like(means)).clip(lower=0)
    hi = (runs.max().unstack().reindex_like(means) - means).clip(lower=0)
    yerr = np.stack([np.stack([lo[v], hi[v]]) for v in means.columns])  # (variants, 2, games)
    fig, ax = plt.subplots(figsize=(7, 3.4))
    means.plot.bar(ax=ax, yerr=yerr, capsize=2, rot=0, width=0.8)
    ax.axhline(1.0, color="black", lw=0.8)
    for i, g in enumerate(means.index):
        if means.loc[g].isna().all():
            ax.text(i, 0.05, "undefined\n(PAAC at\nrandom level)", ha="center", va="bottom",
                    fontsize=7)
    ax.set_ylabel("AUC / PAAC AUC")
    ax.set_xlabel("")
    ax.set_title("Fig. 6.7: data efficiency relative to PAAC")
    ax.legend(ncols=len(means.columns), fontsize=8, loc="upper center",
              bbox_to_anchor=(0.5, -0.1), frameon=False)
    _save(fig, path)


def _auc_section(r: _Report) -> list[str]:
    """Table 6.1 and Fig. 6.7: AUC ratios to PAAC, with PAAC's own seed noise."""
    done, games, variants = r.done, r.games, r.variants
    points, window, thesis, out = r.points, r.window, r.thesis, r.out
    text: list[str] = []
    aucs = r.aucs = _auc_tables(points, done, games, variants, window, thesis)
    if aucs:
        table, summary, per_run, seeds = aucs
        write_table(table, out / "auc_ratio_per_game.csv")
        write_table(per_run, out / "auc_per_run.csv")
        write_table(summary, out / "table_6_1_auc.csv")
        text += ["## Table 6.1: AUC / PAAC AUC", "",
                 "AUC of each bonus's reward curve over steps (trapezoid), divided by the PAAC run "
                 "of the same game and seed, averaged over seeds. This table uses the "
                 "random-score-shifted curves (return - random score), which keep the ratio "
                 "meaningful for negative returns (Pong); both ratios per run are in "
                 "auc_per_run.csv. The thesis's values sit beside ours. An average row is "
                 "the mean of the games' ratios with a 95% t interval over seeds (each game's "
                 "mean over its seeds, their variances summed, Satterthwaite's degrees of "
                 f"freedom) and its standard error (SE), from {M.RUNS_FOR_INTERVAL} seeds a "
                 "game on. A game whose PAAC "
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
                     "of an average row is its own standard error (SE above), which shrinks "
                     "with the seeds and games it averages.", ""]
        _auc_figure(table, per_run, out / "fig_6_7_auc.png")
        text += ["Fig. 6.7: bars are the mean over seeds, whiskers the seeds' min..max.", "",
                 "![AUC bars](fig_6_7_auc.png)", ""]
    return text


def _scores_section(r: _Report) -> list[str]:
    """Table 6.2: final scores (the table: table_6_2_scores.csv, always written)."""
    scores = r.scores
    return ["## Table 6.2: final scores", "",
            "Mean raw return of each run's final evaluation (stochastic policy, no-op starts); "
            "'best' is the best seed, as the thesis reports, beside the mean over seeds with a "
            "95% t-interval.", "", md_table(scores), ""]


def _aggregate_section(r: _Report) -> list[str]:
    """Aggregates across games and runs (Agarwal et al. 2021)."""
    done, games, variants, out = r.done, r.games, r.variants, r.out
    text: list[str] = []
    agg = _aggregates(done, games, variants)
    if agg is not None:
        table, poi, norm, left_out = agg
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
        fig = _performance_profiles(norm, out)
        if fig:
            text += ["Performance profiles: the fraction of runs whose normalised score "
                     "exceeds tau, band = 95% stratified bootstrap interval (drawn only where "
                     f"every game has {M.BOOTSTRAP_MIN_RUNS} runs).", "",
                     f"![performance profiles]({fig})", ""]
    return text


def _ddm_section(r: _Report) -> list[str]:
    """Fig. 6.8: the DDM's training losses."""
    done, points, out = r.done, r.points, r.out
    text: list[str] = []
    fig = _ddm_losses(points, done, out)
    if fig:
        text += ["## DDM training losses (Fig. 6.8)", "", f"![DDM losses]({fig})", ""]
    return text


def _reconstructions_section(r: _Report) -> list[str]:
    """Figs. 6.1-6.5: reconstructions, Breakout's objects, predictions."""
    done, out = r.done, r.out
    text: list[str] = []
    rec, pred = _samples(done, out)
    if rec:
        text += ["## Reconstructions (Figs. 6.1, 6.2)", "", f"![reconstructions]({rec})", ""]
        objects = _breakout_objects(done)
        if objects is not None:
            write_table(objects, out / "breakout_objects.csv")
            text += ["Breakout's moving objects in the reconstructions (section 6.1: paddle by "
                     "200k steps, ball only after ~1.9M): contrast = (recon on the object - recon "
                     "on the background) / (the same in the frame), 8 frames per sample; 1 = as "
                     "sharp as the frame, 0 = invisible, — = no object in view.", "",
                     md_table(objects.reset_index("run")), ""]
        text += ["## DDM predictions (Figs. 6.3-6.5)", "", f"![predictions]({pred})", ""]
    return text


def _timing_section(r: _Report) -> list[str]:
    """Figs. 6.10, 6.11: steps/s, slowdowns, phases, and whether the machine was quiet."""
    done, variants, points, thesis, out = r.done, r.variants, r.points, r.thesis, r.out
    text: list[str] = []
    timing = timing_table(points, done, variants)
    if timing is not None:
        fig = _timing_figure(timing, points, done, variants, out)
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
            if {du, dl} <= set(timing.index) and _same_machine(timing.loc[du, "machine"],
                                                                timing.loc[dl, "machine"]):
                ratio = timing.loc[dl, "steps_per_s"] / timing.loc[du, "steps_per_s"]
                ref = f" (thesis: {thesis['du_vs_dl']})" if "du_vs_dl" in thesis else ""
                text += [f"DU / DL wall time here: {ratio:.3f}{ref}.", ""]
        cores = _cores(done) or 1
        verdicts = {n: _quiet(_windows(points, d), cores) for n, d in zip(done["name"], done["dir"])}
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


# the sections in the order a report shows them (the study's [report] sections pick them)
SECTIONS = [("runs", _runs_section), ("curves", _curves_section), ("auc", _auc_section),
            ("scores", _scores_section), ("aggregate", _aggregate_section),
            ("ddm", _ddm_section), ("reconstructions", _reconstructions_section),
            ("timing", _timing_section)]


@dataclass
class _Report:
    """What every section of an Atari report reads: the runs (all, and the COMPLETED ones),
    their games and variants, the metric points, the study's [report] and [thesis] tables."""
    study: object
    scale: str
    runs: pd.DataFrame
    done: pd.DataFrame
    games: list[str]
    variants: list[str]
    points: Metrics
    window: int                  # smoothing of the learning curves [episodes]
    thesis: dict
    out: Path
    listing: pd.DataFrame        # runs.csv
    scores: pd.DataFrame         # table_6_2_scores.csv
    aucs: tuple | None = None    # the AUC section's tables, for the claims


def _labelled(runs: pd.DataFrame) -> pd.DataFrame:
    """The run table with game, seed, name and variant columns (and res.eval_mean)."""
    axes = [c[len("axis."):] for c in runs.columns if c.startswith("axis.")]
    runs = runs.assign(game=runs["cfg.game"], seed=runs["cfg.seed"], name=runs["run"],
                       variant=[_variant(r, axes) for _, r in runs.iterrows()])
    if "res.eval_mean" not in runs:
        runs["res.eval_mean"] = np.nan
    return runs


def claims_evidence(study, runs: pd.DataFrame, points: Metrics):
    """(the claims' Evidence, the study's claim names) from its run table: what the report's
    claims section and `mbpaac study plan` read."""
    runs = _labelled(runs)
    done = runs[runs["status"] == "COMPLETED"]
    games, variants = list(dict.fromkeys(runs["game"])), list(dict.fromkeys(runs["variant"]))
    cfg, thesis = study.data.get("report", {}), study.data.get("thesis", {})
    aucs = _auc_tables(points, done, games, variants, int(cfg.get("smoothing_episodes", 50)),
                       thesis)
    return _evidence(done, runs[runs["status"] != "COMPLETED"], aucs, thesis), cfg.get("claims", [])


def _evidence(done, pending, aucs, thesis):
    """The claims' inputs from the report's tables (claims.Evidence)."""
    from mbpaac.report import claims as C

    return C.Evidence(done, aucs[2].reset_index() if aucs else None, _breakout_objects(done),
                      _eval_returns(done), pending, thesis)


def build(study, scale, runs: pd.DataFrame, problems: list[str], out: Path,
          points: Metrics) -> Path:
    """The report: the header, then each section the study's [report] asks for, in order;
    the run listing and the final-score table are written as CSV either way."""
    from mbpaac.study.spec import REPORT_SECTIONS

    cfg = study.data.get("report", {})
    sections = set(cfg.get("sections", REPORT_SECTIONS["atari"]))  # what the study asks for
    runs = _labelled(runs)
    done = runs[runs["status"] == "COMPLETED"]
    games = list(dict.fromkeys(runs["game"]))
    variants = list(dict.fromkeys(runs["variant"]))
    thesis = study.data.get("thesis", {})
    steps = sorted(set(runs["cfg.total_steps"]))
    listing = runs.set_index("run")[["status", "game", "variant", "seed", "cfg.total_steps",
                                     "res.eval_mean"] + (["res.mean_return_last_100"]
                                                         if "res.mean_return_last_100" in runs else [])]
    write_table(listing, out / "runs.csv")
    scores = _scores(done, runs, games, variants, thesis)
    write_table(scores, out / "table_6_2_scores.csv")
    r = _Report(study, scale, runs, done, games, variants, points,
                int(cfg.get("smoothing_episodes", 50)), thesis, out, listing, scores)
    text = [header(study, scale, runs, problems, ", ".join(f"{s:,}" for s in steps) + " agent steps")]
    for name, section in SECTIONS:
        if name in sections:
            text += section(r)
    if "agent" in sections:
        text += _agent_section(study, scale, runs, out)
    if "claims" in sections:
        text += _claims_section(cfg.get("claims", []), done, runs[runs["status"] != "COMPLETED"],
                                r.aucs, out, thesis)
    (out / "README.md").write_text("\n".join(text))
    return out / "README.md"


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


def _claims_section(names, done, pending, aucs, out, thesis) -> list[str]:
    from mbpaac.report import claims as C
    from mbpaac.report import power as P

    ev = _evidence(done, pending, aucs, thesis)
    table = C.check(names, ev)
    write_table(table.set_index("claim"), out / "claims.csv")
    plan = P.table(P.plan(names, ev))
    write_table(plan, out / "power.csv")
    table = table.assign(power=[_power_line(plan, c) for c in table["claim"]])
    return ["## The thesis's claims, checked", "",
            "Each claim of the thesis's section for this experiment, checked against these runs: "
            f"{C.SUPPORTED}, {C.NOT_SUPPORTED}, or {C.UNTESTABLE} (and why). A claim about a "
            "difference between methods is decided only by a 95% interval over seeds "
            f"(a {M.INTERVAL_METHOD}) that lies on one side of 0; under "
            f"{M.RUNS_FOR_INTERVAL} runs a side there is no interval, and the verdict says "
            "how few runs it rests on (and which sides are that thin). A claim that one method "
            "beats all the others is not supported while a rival has no run yet (the verdict "
            "names it), and refuted by one rival clearly ahead however few runs the others "
            "have; a claim over "
            "AUC ratios leaves out (and names) a game whose PAAC is at random level, as Table "
            "6.1's average rows do. An object counts as reconstructed once its contrast "
            f"exceeds {C.VISIBLE} (breakout_objects.csv).", "",
            "The power column: the runs a side that would give 80% power at alpha 0.05 for the "
            "thesis's own effect, from the spread of these runs (noncentral t on Welch's, over "
            "games Satterthwaite's, degrees of freedom), the range that the spread's own "
            "uncertainty gives (80% chi-square interval of a standard deviation), and the runs "
            "to add (power.csv; `mbpaac study plan` adds their hours on the machine it runs "
            "on). A claim over one run's episodes or samples has none.", "",
            md_table(table.set_index("claim")), "",
            "Verdicts: " + (C.verdict_counts(table) or "none (no COMPLETED run to check)") + ".",
            ""]


def _power_line(plan: pd.DataFrame, claim: str) -> str:
    """'n = 4 a side (2..31) for +0.111; add Seaquest: DU +1, PAAC +1' for a planned claim."""
    if claim not in plan.index:  # claims on single runs' samples or episodes
        return "no plan: it rests on single runs (a second seed a side gives a spread)"
    r = plan.loc[claim]
    if r["seeds_a_side"] == "-":
        return r["note"] or "-"
    if r["seeds_a_side"] == "inf":
        return "no budget decides it: " + r["note"] if r["note"] else "no budget decides it"
    effect = f" for {r['effect']}" if r["effect"] != "-" else ""
    have = f"; {r['runs_now']} now"
    add = f"; add {r['runs_to_add']}" if r["runs_to_add"] != "-" else "; enough runs already"
    return f"n = {r['seeds_a_side']} a side ({r['seeds_range']}){effect}{have}{add}"
