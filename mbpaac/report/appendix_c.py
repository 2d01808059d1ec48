"""Appendix C report: Figs. C.1-C.3, the uncertainty table and the thesis's claims checked."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from mbpaac.report.common import header, md_table, write_table  # noqa: E402
from mbpaac.appendix_c.data import true_function  # noqa: E402

METRICS = ["std_inside", "std_gap", "std_outside", "nll", "rmse", "predict_ms"]
FIGURES = {"C.1": (["relu_mc", "tanh_mc"], "MC dropout: ReLU (left) vs Tanh (right)"),
           "C.2": (["boot4", "boot2"], "Bootstrap: 4 heads (left) vs 2 heads (right)"),
           "C.3": (["boot4_mc"], "4 bootstrap heads + MC dropout")}


def _panel(ax, run_dir: Path, title: str) -> None:
    s = np.load(Path(run_dir) / "samples.npz")
    g, m, sd = s["grid"], s["mean"], s["std"]
    ax.fill_between(g, m - 2 * sd, m + 2 * sd, color="tab:green", alpha=0.25, label="±2 std")
    ax.fill_between(g, m - sd, m + sd, color="tab:blue", alpha=0.35, label="±1 std")
    ax.plot(g, true_function(g), color="tab:green", lw=1.2, label="true function")
    ax.plot(g, m, color="navy", lw=1.2, label="predictive mean")
    ax.plot(s["x"], s["y"], "o", color="tab:red", ms=2.5, label="data")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x")
    ax.set_ylim(min(s["y"].min(), m.min()) - 1.5, max(s["y"].max(), m.max()) + 1.5)


def _figure(runs: pd.DataFrame, models: list[str], title: str, path: Path) -> bool:
    done = runs[runs["status"] == "COMPLETED"]
    picks = []
    for model in models:
        rows = done[done["cfg.name"] == model].sort_values("cfg.seed")
        if len(rows):
            picks.append((model, rows.iloc[0]))
    if not picks:
        return False
    fig, axes = plt.subplots(1, len(picks), figsize=(5.5 * len(picks), 4), squeeze=False)
    for ax, (model, row) in zip(axes[0], picks):
        _panel(ax, Path(row["dir"]), f"{model} (seed {row['cfg.seed']})")
    axes[0][0].set_ylabel("y")
    axes[0][-1].legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _claims(per_seed: pd.DataFrame) -> list[str]:
    """Each thesis claim -> a line saying whether the numbers support it, and how often."""
    def val(model, col):
        return per_seed[per_seed["cfg.name"] == model].set_index("cfg.seed")[f"res.{col}"]

    lines = []
    try:
        relu = val("relu_mc", "std_outside") / val("relu_mc", "std_inside")
        tanh = val("tanh_mc", "std_outside") / val("tanh_mc", "std_inside")
        relu, tanh = relu.align(tanh, join="inner")  # seeds both have (one may be missing)
        if not len(relu):
            raise KeyError("no common seed")
        n = int((relu > tanh).sum())
        lines.append(f"ReLU's uncertainty grows away from the data, Tanh's does not: outside/inside "
                     f"std ratio ReLU {relu.mean():.2f} vs Tanh {tanh.mean():.2f} (mean over "
                     f"seeds); ReLU's is larger in {n}/{len(relu)} seeds -> "
                     f"{'supported' if n > len(relu) / 2 else 'not supported'}.")
    except (KeyError, ZeroDivisionError):
        lines.append("ReLU vs Tanh: runs missing, not checked.")
    for a, b, text in (("boot4", "boot2", "4 heads give more uncertainty than 2"),):
        try:
            for region in ("gap", "outside"):
                va, vb = val(a, f"std_{region}").align(val(b, f"std_{region}"), join="inner")
                if not len(va):
                    raise KeyError("no common seed")
                n = int((va > vb).sum())
                more_seeds, more_mean = n > len(va) / 2, va.mean() > vb.mean()
                verdict = ("supported" if more_seeds and more_mean else
                           "not supported" if not (more_seeds or more_mean) else "mixed")
                lines.append(f"{text} ({region}): mean {va.mean():.3f} vs {vb.mean():.3f}; larger "
                             f"in {n}/{len(va)} seeds -> {verdict}.")
        except KeyError:
            lines.append(f"{text}: runs missing, not checked.")
    try:
        combo = val("boot4_mc", "std_outside")
        others = {m: val(m, "std_outside") for m in ("relu_mc", "boot4", "boot2", "tanh_mc")}
        widest = all(combo.mean() > o.mean() for o in others.values())
        lines.append("4 heads + MC dropout widest (outside the data): "
                     + ", ".join(f"{m} {o.mean():.3f}" for m, o in others.items())
                     + f" vs boot4_mc {combo.mean():.3f} -> {'supported' if widest else 'not supported'}.")
    except KeyError:
        lines.append("heads + dropout: runs missing, not checked.")
    try:
        mc, bs = val("relu_mc", "predict_ms"), val("boot4", "predict_ms")
        lines.append(f"MC dropout faster than 4-head bootstrap per prediction: {mc.mean():.2f} ms "
                     f"(T=100 passes) vs {bs.mean():.2f} ms (one pass, 4 fused heads) -> "
                     f"{'supported' if mc.mean() < bs.mean() else 'not supported'} here; the thesis "
                     "code ran one session call per head.")
    except KeyError:
        lines.append("timing: runs missing, not checked.")
    return lines


def build(study, scale: str, runs: pd.DataFrame, problems: list[str], out: Path,
          points=None) -> Path:
    from mbpaac.report.checks import REPORT_SECTIONS

    sections = set(study.data.get("report", {}).get("sections", REPORT_SECTIONS["appendix_c"]))
    done = runs[runs["status"] == "COMPLETED"]
    steps = sorted(set(runs["cfg.steps"]))
    text = [header(study, scale, runs, problems, f"{', '.join(map(str, steps))} Adam steps"), ""]
    if len(done):
        cols = [f"res.{m}" for m in METRICS if f"res.{m}" in done]
        agg = done.groupby("cfg.name", sort=False)[cols].agg(["mean", "std"])
        agg.columns = [f"{c[0][4:]}_{c[1]}" for c in agg.columns]
        agg.insert(0, "seeds", done.groupby("cfg.name", sort=False).size())
        agg.index.name = "model"
        write_table(agg, out / "uncertainty.csv")
        means = agg[[c for c in agg.columns if c.endswith("_mean")]]
        means.columns = [c[:-5] for c in means.columns]
        if "uncertainty" in sections:
            text += ["## Uncertainty by region (mean over seeds; std in uncertainty.csv)", "",
                     "std_* is the mean predictive std on the grid inside the data intervals, in "
                     "the gap between them, and outside them; NLL and RMSE are on held-out points "
                     "from the data intervals (NLL adds the training residual as aleatoric "
                     "noise).", "", md_table(means), ""]
        if "claims" in sections:
            text += ["## The thesis's claims, checked", ""]
            text += [f"- {line}" for line in _claims(done)]
            text.append("")
    for fig, (models, title) in FIGURES.items() if "figures" in sections else ():
        name = f"fig_{fig.replace('.', '_')}.png"
        if _figure(runs, models, f"Fig. {fig}: {title}", out / name):
            text += [f"## Fig. {fig}", "", f"![Fig. {fig}]({name})", ""]
        else:
            text += [f"## Fig. {fig}", "", "_no completed run for this figure_", ""]
    (out / "README.md").write_text("\n".join(text))
    return out / "README.md"
