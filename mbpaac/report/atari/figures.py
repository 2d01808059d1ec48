"""The Atari report's figures: each draws tables `tables.AtariTables` (or the points) hold
into one PNG in the report folder and returns its name."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from mbpaac.config import RANDOM_SCORES  # noqa: E402
from mbpaac.report import metrics as M  # noqa: E402
from mbpaac.report.atari.tables import curve  # noqa: E402


def _save(fig, path: Path, rect=None) -> None:
    """rect: the part of the figure tight_layout fills (a legend below it keeps the rest)."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=100)
    plt.close(fig)


PANELS_A_ROW = 3  # learning-curve panels per row: a page's width at a legible size


def learning_curves(points, done, games, variants, window, out, title,
                    provisional: dict | None = None) -> str | None:
    """Figs. 6.6/6.9: one panel per game that has a curve, PANELS_A_ROW to a row, one colour
    per variant in every panel and one legend below them all (each entry: its seeds a game);
    a game with no curve yet gets no panel, and the figure names it."""
    provisional = provisional or {}
    if done.empty and not provisional:
        return None
    curves_of = {}
    for game in games:
        for v in variants:
            rows = done[(done["game"] == game) & (done["variant"] == v)]
            got = [c for c in (curve(points, d, window) for d in rows["dir"]) if c is not None]
            if got:
                curves_of[(game, v)] = got
    drawn = [g for g in games if any((g, v) in curves_of or (g, v) in provisional
                                     for v in variants)]
    if not drawn:
        return None
    cols = min(PANELS_A_ROW, len(drawn))
    nrows = -(-len(drawn) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(max(8.0, 4.4 * cols), 3.2 * nrows + 0.9),
                             squeeze=False)
    colours = {v: f"C{i}" for i, v in enumerate(variants)}
    seeds: dict[str, set[int]] = {}
    for ax, game in zip(axes.flat, drawn):
        for v in variants:
            curves = curves_of.get((game, v))
            if not curves:
                continue
            seeds.setdefault(v, set()).add(len(curves))
            end = min(c[0].max() for c in curves)
            grid = np.linspace(0, end, 200)
            ys = np.stack([M.on_grid(st, y, grid) for st, y in curves])
            lo, hi, _ = M.curve_band(ys)
            ax.plot(grid, ys.mean(0), color=colours[v], lw=1.4, label=v)
            if len(ys) > 1:
                ax.fill_between(grid, lo, hi, color=colours[v], alpha=0.18, lw=0)
        for v in variants:  # runs not COMPLETED yet: what they show so far, dashed
            for st, y, reached, status in provisional.get((game, v), []):
                seeds.setdefault(v, set())
                ax.plot(st, y, color=colours[v], lw=1.2, ls="--")
                ax.annotate(f"{status} at {reached / 1e6:.1f}M", (st[-1], y[-1]), fontsize=7,
                            color=colours[v], xytext=(-4, 4), textcoords="offset points",
                            ha="right")
        if game in RANDOM_SCORES:
            ax.axhline(RANDOM_SCORES[game], color="grey", ls=":", lw=1)
        ax.set_title(game, fontsize=11)
        ax.set_xlabel("agent steps", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    for ax in list(axes.flat)[len(drawn):]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_ylabel(f"return (moving avg, {window} ep.)", fontsize=9)

    def runs_label(v: str) -> str:
        k = sorted(seeds[v])
        if not k:
            return f"{v} (none COMPLETED yet)"
        n = f"{k[0]}" if len(k) == 1 else f"{k[0]}-{k[-1]}"
        return f"{v} ({n} COMPLETED seed{'s' if k[-1] > 1 else ''} a game)"

    handles = [plt.Line2D([], [], color=colours[v], lw=2) for v in variants if v in seeds]
    labels = [runs_label(v) for v in variants if v in seeds]
    handles.append(plt.Line2D([], [], color="grey", ls=":", lw=1))
    labels.append("random (thesis)")
    if provisional:
        handles.append(plt.Line2D([], [], color="grey", ls="--", lw=1.2))
        labels.append("dashed: a run not COMPLETED, so far (provisional)")
    fig.legend(handles, labels, loc="lower center", ncols=min(len(labels), 4), fontsize=9,
               frameon=False)
    ran = set(done["game"]) | {g for g, _ in provisional}
    why = {"no COMPLETED run yet": [g for g in games if g not in drawn and g not in ran],
           "no episode ended in its runs": [g for g in games if g not in drawn and g in ran]}
    notes = "; ".join(f"{w}: {', '.join(gs)}" for w, gs in why.items() if gs)
    fig.suptitle(title + (f"\n({notes})" if notes else ""), fontsize=12)
    _save(fig, out / "fig_learning_curves.png", rect=(0, 0.9 / (3.2 * nrows + 0.9), 1, 1))
    return "fig_learning_curves.png"


def auc_figure(table: pd.DataFrame, intervals: pd.DataFrame, path: Path) -> None:
    """Fig. 6.7: per game, each bonus's ratio of mean AUCs to PAAC's; whiskers its 95%
    interval (intervals: claims.measurements, the interval the report's measurements give)
    where the game has 2 runs a side or more; a bar of one run a side is hatched and has no
    whisker (one run has no spread to draw); a game whose ratio is undefined is labelled so,
    not left as an empty slot."""
    means = table.apply(pd.to_numeric, errors="coerce")
    iv = (intervals.set_index(["game", "variant"]) if len(intervals)
          else pd.DataFrame(columns=["unpaired_low", "unpaired_high", "runs_a_side"]))

    def cell(g, v, col, default=np.nan):
        return iv.loc[(g, v), col] if (g, v) in iv.index else default

    lo = pd.DataFrame({v: [means.loc[g, v] - cell(g, v, "unpaired_low") for g in means.index]
                       for v in means.columns}, index=means.index).clip(lower=0)  # nan kept
    hi = pd.DataFrame({v: [cell(g, v, "unpaired_high") - means.loc[g, v] for g in means.index]
                       for v in means.columns}, index=means.index).clip(lower=0)
    yerr = np.stack([np.stack([lo[v], hi[v]]) for v in means.columns])  # nan: no whisker
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    means.plot.bar(ax=ax, yerr=yerr, capsize=2, rot=0, width=0.8)
    from matplotlib.container import BarContainer

    bar_sets = [c for c in ax.containers if isinstance(c, BarContainer)]
    for v, bars in zip(means.columns, bar_sets):
        for g, bar in zip(means.index, bars):
            if cell(g, v, "runs_a_side", 0) == 1:  # one run a side: no spread, said so
                bar.set_hatch("///")
                bar.set_edgecolor("white")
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
    if any(cell(g, v, "runs_a_side", 0) == 1 for g in means.index for v in means.columns):
        fig.text(0.99, 0.01, "hatched: one run a side (no interval)", ha="right", fontsize=7)
    _save(fig, path)


def performance_profiles(norm: dict, out: Path, seed=0) -> str | None:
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


def ddm_losses(points, done, out) -> str | None:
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


def _pick_samples(steps: list[int], at=(), max_steps=4) -> list[int]:
    """Indices of the samples (at agent `steps`, ascending) a figure shows: the one nearest
    each step of `at` that the run reaches (a thesis figure's own steps), then its last and
    first sample, then evenly spaced ones, up to `max_steps`, in step order. Without `at`:
    `max_steps` evenly spaced samples, first and last among them."""
    n = len(steps)
    even = [int(i) for i in np.unique(np.linspace(0, n - 1, min(max_steps, n)).astype(int))]
    if not at:
        return even
    pick: list[int] = []
    for want in at:
        if want <= steps[-1] * 1.05:
            pick.append(int(np.argmin(np.abs(np.asarray(steps) - want))))
    for i in [n - 1, 0, *even]:
        if len(set(pick)) >= max_steps:
            break
        pick.append(i)
    return sorted(set(pick))[:max_steps]


def samples(done, out, at=(), max_runs=6, max_steps=4) -> tuple[str | None, str | None]:
    """Figs. 6.1-6.5 from the runs' saved samples: frames and reconstructions at up to
    `max_steps` sample steps a run (those nearest the steps of `at` first), and each run's
    newest predictions."""
    runs = []
    for _, r in done.iterrows():
        files = sorted((Path(r["dir"]) / "samples").glob("step_*.npz"))
        if files:
            steps = [int(f.stem.split("_")[1]) for f in files]
            runs.append((r["name"], [files[i] for i in _pick_samples(steps, at, max_steps)]))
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


def timing_figure(t: pd.DataFrame, points, done, variants, out: Path) -> str:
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
