"""The thesis's Atari claims as checks: each a plain function of the report's tables that
returns rows (claim, verdict, evidence), verdict one of VERDICTS. No plotting, no I/O.

A study lists the claims its report checks in `[report] claims = [...]` (names of CLAIMS;
mbpaac.study.spec.ATARI_CLAIMS holds the same names, for validation below the report layer).

Inputs (`Evidence`): `done` one row per COMPLETED run (variant, game, seed, name, cfg.*,
res.*, dir); `pending` the same for the study's other runs (not COMPLETED yet: a verdict
over part of the grid says so); `auc` one row per (game, variant, seed) with
`auc_ratio_random_shifted` and `paac_above_random` (NaN ratio = undefined); `objects` the
Breakout object contrast per (run, step) with columns paddle, ball; `eval_returns` run name ->
final evaluation returns; `auc_noise` the AUC ratio's seed noise (PAAC seed vs seed).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from mbpaac.config import RANDOM_SCORES
from mbpaac.report import metrics as M

SUPPORTED, NOT_SUPPORTED, UNTESTABLE = "supported", "not supported", "not testable at this scale"
VERDICTS = (SUPPORTED, NOT_SUPPORTED, UNTESTABLE)
VISIBLE = 0.5  # an object counts as reconstructed once its contrast exceeds this
# A gap in mean paddle/ball contrast below this is a tie, not "sharper" or "best": once a
# run's paddle is learnt its paddle contrast moves by up to ~0.07 between neighbouring samples
# and its mean paddle/ball contrast by ~0.03 (attention_loss/cpu breakout_objects.csv).
TIE = 0.05


@dataclass
class Evidence:
    done: pd.DataFrame
    auc: pd.DataFrame | None = None
    objects: pd.DataFrame | None = None
    eval_returns: dict = field(default_factory=dict)
    pending: pd.DataFrame | None = None
    # seed noise of an AUC ratio: how far PAAC's own seeds' ratio strays from 1
    # (metrics.seed_spread of the report's auc_paac_seeds.csv); None with one PAAC seed
    auc_noise: float | None = None


def _so_far(ev: Evidence, variants=None) -> str:
    """'; provisional: ... not COMPLETED yet' for the pending runs (of `variants`), else ''."""
    p = ev.pending
    if p is not None and variants is not None and "variant" in p:
        p = p[p["variant"].isin(list(variants))]
    if p is None or p.empty:
        return ""
    return f"; provisional: {', '.join(p['name'])} not COMPLETED yet"


def _row(claim: str, verdict: str, evidence: str) -> dict:
    assert verdict in VERDICTS
    return {"claim": claim, "verdict": verdict, "evidence": evidence}


def _ratios(ev: Evidence) -> dict[str, np.ndarray]:
    """variant -> per-(game, seed) random-shifted AUC ratios (NaN = undefined)."""
    if ev.auc is None or ev.auc.empty:
        return {}
    a = ev.auc.reset_index() if "variant" not in ev.auc else ev.auc
    return {v: g["auc_ratio_random_shifted"].to_numpy(float) for v, g in a.groupby("variant")}


def _noise(ev: Evidence) -> float | None:
    return None if ev.auc_noise is None or np.isnan(ev.auc_noise) else float(ev.auc_noise)


def _noise_text(ev: Evidence) -> str:
    n = _noise(ev)
    return "" if n is None else f"; seed noise {n:.3f} (PAAC seed vs seed, auc_paac_seeds.csv)"


def bonus_matches_paac(ev: Evidence) -> list[dict]:
    """6.4: every bonus at least matches PAAC's AUC (Table 6.1: all ratios >= 1). A ratio
    below 1 by less than the seed noise (r > 1 / (1 + noise)) can't tell: not testable."""
    claim = "6.4: {v}'s AUC at least matches PAAC's (ratio >= 1)"
    noise = _noise(ev)
    rows = []
    for v, r in _ratios(ev).items():
        if not len(r) or np.isnan(r).any():
            rows.append(_row(claim.format(v=v), UNTESTABLE, "AUC ratio undefined: PAAC's "
                             "returns are not clearly above random over the span"))
            continue
        spread = f" (seeds {r.min():.3f}..{r.max():.3f})" if len(r) > 1 else " (one seed)"
        text = f"ratio {r.mean():.3f}{spread}" + _noise_text(ev) + _so_far(ev, [v, "PAAC"])
        if len(r) > 1 and r.min() < 1 <= r.max():
            rows.append(_row(claim.format(v=v), UNTESTABLE, text + ": the seeds disagree"))
        elif noise is not None and 1 / (1 + noise) < r.mean() < 1:
            rows.append(_row(claim.format(v=v), UNTESTABLE, text + ": below 1 by less than "
                             "the seed noise"))
        else:
            rows.append(_row(claim.format(v=v), SUPPORTED if r.mean() >= 1 else NOT_SUPPORTED,
                             text))
    return rows


def du_best(ev: Evidence) -> list[dict]:
    """6.4: DU has the best AUC ratio of the bonuses (Table 6.1: 1.111); a lead within the
    seed noise (DU <= runner-up * (1 + noise)) is a tie."""
    claim = "6.4: DU has the best AUC ratio of the bonuses"
    ratios = _ratios(ev)
    if "DU" not in ratios or len(ratios) < 2:
        return [_row(claim, UNTESTABLE, "needs DU and another bonus with AUC ratios"
                     + _so_far(ev))]
    if any(np.isnan(r).any() or not len(r) for r in ratios.values()):
        return [_row(claim, UNTESTABLE, "some AUC ratios undefined (PAAC at random level)")]
    means = {v: float(r.mean()) for v, r in ratios.items()}
    best = max(means, key=means.get)
    text = ", ".join(f"{v} {m:.3f}" for v, m in sorted(means.items(), key=lambda x: -x[1]))
    text += _noise_text(ev)
    runner_up = max(m for v, m in means.items() if v != "DU")
    noise = _noise(ev)
    tie = best == "DU" and noise is not None and means["DU"] <= runner_up * (1 + noise)
    text += ": DU ahead by less than the seed noise, a tie" if tie else ""
    return [_row(claim, SUPPORTED if best == "DU" and not tie else NOT_SUPPORTED,
                 text + _so_far(ev))]


def du_best_final(ev: Evidence) -> list[dict]:
    """6.4 (Table 6.2): DU's final score beats every other method's, best run against best run
    as the thesis reports it; "beats" = the Welch 95% interval of the gap in mean evaluation
    return to the runner-up lies above 0 (a gap within the episodes' noise is not a win)."""
    rows = []
    if ev.done.empty or "variant" not in ev.done:
        return [_row("6.4: DU's final score is the best of all methods (Table 6.2)", UNTESTABLE,
                     "no COMPLETED runs" + _so_far(ev))]
    for game, g in ev.done.groupby("game"):
        claim = f"6.4: DU's final score is the best of all methods on {game} (Table 6.2)"
        best = {}                                   # variant -> returns of its best run
        for _, r in g.iterrows():
            x = np.asarray(ev.eval_returns.get(r["name"], []), float)
            if len(x) and (r["variant"] not in best or x.mean() > best[r["variant"]].mean()):
                best[r["variant"]] = x
        if "DU" not in best or len(best) < 2:
            rows.append(_row(claim, UNTESTABLE, "needs DU and another method with final "
                             "evaluations" + _so_far(ev)))
            continue
        order = sorted(best, key=lambda v: -best[v].mean())
        text = ", ".join(f"{v} {best[v].mean():.2f} ({len(best[v])} ep.)" for v in order)
        rival = order[1] if order[0] == "DU" else order[0]
        d, lo, hi = M.mean_diff_ci(best["DU"], best[rival])
        text += f"; DU - {rival} = {d:+.2f}"
        if np.isnan(lo):
            rows.append(_row(claim, UNTESTABLE, text + ": too few episodes for an interval"))
            continue
        text += f" [95% CI {lo:+.2f}, {hi:+.2f}]"
        win = order[0] == "DU" and lo > 0
        text += "" if win or order[0] != "DU" else ": DU ahead within noise"
        rows.append(_row(claim, SUPPORTED if win else NOT_SUPPORTED, text + _so_far(ev)))
    return rows


def beats_random(ev: Evidence) -> list[dict]:
    """6.4.3: with no extrinsic reward, DL and DU still score above random (95% t-interval
    over the final evaluation's episodes above the thesis's random score)."""
    rows = []
    for _, r in ev.done.iterrows():
        game, returns = r["game"], np.asarray(ev.eval_returns.get(r["name"], []), float)
        claim = f"6.4.3: {r['variant']} without game reward beats random on {game}"
        rand = RANDOM_SCORES.get(game)
        if rand is None or len(returns) < 2:
            rows.append(_row(claim, UNTESTABLE, f"{len(returns)} evaluation episodes"))
            continue
        m, lo, hi = M.mean_with_ci(returns)
        text = (f"mean {m:.2f} [95% CI {lo:.2f}, {hi:.2f}] over {len(returns)} episodes vs "
                f"random {rand}")
        rows.append(_row(claim, SUPPORTED if lo > rand else NOT_SUPPORTED, text))
    return rows


def _first_visible(ev: Evidence, run: str, obj: str) -> tuple[int | None, int | None]:
    """(first sample step with contrast > VISIBLE, last sample step) of a run."""
    if ev.objects is None or run not in ev.objects.index.get_level_values("run"):
        return None, None
    s = ev.objects.loc[run, obj].dropna()
    if s.empty:
        return None, None
    above = s[s > VISIBLE]
    return (int(above.index[0]) if len(above) else None), int(s.index.max())


def _runs_where(ev: Evidence, key: str, value) -> list[str]:
    if f"cfg.{key}" not in ev.done:
        return []
    return list(ev.done.loc[ev.done[f"cfg.{key}"] == value, "name"])


def paddle_by_200k(ev: Evidence) -> list[dict]:
    """6.1: the CD autoencoder reconstructs the paddle by ~200k steps."""
    claim, rows = "6.1: CD reconstructs the paddle by 200k steps", []
    for run in _runs_where(ev, "ae_arch", "cd"):
        first, last = _first_visible(ev, run, "paddle")
        if last is None:
            rows.append(_row(claim, UNTESTABLE, f"{run}: no reconstruction samples"))
        elif first is not None:
            rows.append(_row(claim, SUPPORTED if first <= 200_000 else NOT_SUPPORTED,
                             f"{run}: paddle contrast > {VISIBLE} first at {first:,}"))
        elif last < 200_000:
            rows.append(_row(claim, UNTESTABLE, f"{run}: samples end at {last:,} < 200k"))
        else:
            rows.append(_row(claim, NOT_SUPPORTED, f"{run}: paddle never above {VISIBLE} "
                             f"(samples to {last:,})"))
    return rows or [_row(claim, UNTESTABLE, "no CD run")]


def _contrast_at(ev: Evidence, run: str, step: int) -> tuple[float, int] | None:
    """Mean of paddle and ball contrast at the sample nearest `step`, and that step."""
    if ev.objects is None or run not in ev.objects.index.get_level_values("run"):
        return None
    s = ev.objects.loc[run]
    near = int(s.index[np.argmin(np.abs(s.index.to_numpy() - step))])
    return float(np.nanmean(s.loc[near, ["paddle", "ball"]].to_numpy(float))), near


def cd_best(ev: Evidence) -> list[dict]:
    """6.1: CD captures Breakout's moving objects best of the four architectures."""
    claim = "6.1: CD captures the moving objects best (paddle and ball contrast, last sample)"
    if ev.objects is None or "cfg.ae_arch" not in ev.done:
        return [_row(claim, UNTESTABLE, "no reconstruction samples")]
    last = {}
    for _, r in ev.done.iterrows():
        if r["name"] in ev.objects.index.get_level_values("run"):
            last[r["name"]] = (r["cfg.ae_arch"], int(ev.objects.loc[r["name"]].index.max()))
    if len({a for a, _ in last.values()}) < 2 or "cd" not in {a for a, _ in last.values()}:
        return [_row(claim, UNTESTABLE, "needs CD and another architecture" + _so_far(ev))]
    step = min(s for _, s in last.values())
    score = {arch: _contrast_at(ev, run, step)[0] for run, (arch, _) in last.items()}
    if step < 200_000:
        return [_row(claim, UNTESTABLE, f"samples end at {step:,} (< 200k, before the thesis "
                     "saw any object)")]
    best = max(score, key=lambda a: -np.inf if np.isnan(score[a]) else score[a])
    text = f"at {step:,}: " + ", ".join(f"{a} {c:.2f}" for a, c in sorted(score.items()))
    runner_up = max((c for a, c in score.items() if a != "cd" and not np.isnan(c)), default=-np.inf)
    tie = best == "cd" and score["cd"] - runner_up < TIE
    text += f": CD ahead by under {TIE}, a tie" if tie else ""
    text += _so_far(ev)
    return [_row(claim, SUPPORTED if best == "cd" and not tie else NOT_SUPPORTED, text)]


def _attention_pair(ev: Evidence) -> tuple[str, str] | None:
    att, mse = _runs_where(ev, "attention_loss", True), _runs_where(ev, "attention_loss", False)
    return (att[0], mse[0]) if att and mse else None


def ball_earlier_with_attention(ev: Evidence) -> list[dict]:
    """6.2: with the attention loss the ball appears earlier (thesis 1,884k vs 2,028k)."""
    claim = "6.2: the ball is reconstructed earlier with the attention loss"
    pair = _attention_pair(ev)
    if pair is None:
        return [_row(claim, UNTESTABLE, "needs an attention and a plain-MSE run")]
    (fa, la), (fm, lm) = (_first_visible(ev, r, "ball") for r in pair)
    if la is None or lm is None:
        return [_row(claim, UNTESTABLE, "no reconstruction samples")]
    fmt = lambda f, last: f"{f:,}" if f is not None else f"never (to {last:,})"  # noqa: E731
    text = f"ball contrast > {VISIBLE} first at: attention {fmt(fa, la)}, MSE {fmt(fm, lm)}"
    text += _so_far(ev)
    if fa is None and fm is None:
        return [_row(claim, UNTESTABLE, text)]
    if fa is not None and (fm is None or fa < fm):
        return [_row(claim, SUPPORTED, text)]
    return [_row(claim, NOT_SUPPORTED, text)]


def sharper_with_attention(ev: Evidence) -> list[dict]:
    """6.2: the attention loss gives sharper reconstructions at ~205k steps (Fig. 6.2)."""
    claim = "6.2: sharper reconstructions with the attention loss at ~205k steps"
    pair = _attention_pair(ev)
    if pair is None:
        return [_row(claim, UNTESTABLE, "needs an attention and a plain-MSE run")]
    at = [_contrast_at(ev, r, 205_000) for r in pair]
    if any(a is None for a in at):
        return [_row(claim, UNTESTABLE, "no reconstruction samples")]
    (ca, sa), (cm, sm) = at
    if min(sa, sm) < 150_000:
        return [_row(claim, UNTESTABLE, f"samples end at {min(sa, sm):,}, before ~205k")]
    text = f"mean paddle/ball contrast: attention {ca:.2f} (at {sa:,}), MSE {cm:.2f} (at {sm:,})"
    if abs(ca - cm) < TIE:
        text += f": a tie (gap under {TIE})"
    text += _so_far(ev)
    return [_row(claim, SUPPORTED if ca - cm >= TIE else NOT_SUPPORTED, text)]


CLAIMS = {"bonus_matches_paac": bonus_matches_paac, "du_best": du_best,
          "du_best_final": du_best_final,
          "beats_random": beats_random, "paddle_by_200k": paddle_by_200k, "cd_best": cd_best,
          "ball_earlier_with_attention": ball_earlier_with_attention,
          "sharper_with_attention": sharper_with_attention}


def check(names: list[str], ev: Evidence) -> pd.DataFrame:
    """The claims `names`, in order: one row per checked statement."""
    rows = [row for name in names for row in CLAIMS[name](ev)]
    return pd.DataFrame(rows, columns=["claim", "verdict", "evidence"])
