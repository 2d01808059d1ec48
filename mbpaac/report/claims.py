"""The thesis's Atari claims as checks: each a plain function of the report's tables that
returns rows (claim, verdict, evidence), verdict one of VERDICTS. No plotting, no I/O.

A claim about a difference (a bonus against PAAC, DU against the rest, attention against
MSE, CD against the other architectures) is supported or not supported only when a 95%
interval over seeds (Welch's t; over several games t with Satterthwaite's degrees of freedom,
metrics.difference_with_ci) lies on one side of 0; otherwise it is not testable at this scale,
with the interval and its standard error in the evidence.
Under RUNS_FOR_INTERVAL runs a side there is no interval, and the verdict itself says how
few ("not testable at this scale (one run a side)", "... (one run a side on Qbert)" where
only some games are that thin, "... (one run of AL, DL)" where only some sides are); a claim
about single runs says so too ("supported (one run)"). A claim that one method beats all
the others is not supported while a rival has no COMPLETED run ("not testable at this scale
(AL not run yet)"), and refuted by one rival clearly ahead, however thin the others; a claim
over AUC ratios leaves out, and names, a game whose PAAC is at random level.

A study lists the claims its report checks in `[report] claims = [...]`: names from
ATARI_CLAIMS below, each the name of its function here (CLAIMS); report.check_study refuses
any other.

Inputs (`Evidence`): `done` one row per COMPLETED run (variant, game, seed, name, cfg.*,
res.*, dir); `pending` the same for the study's other runs (not COMPLETED yet: a verdict
over part of the grid says so); `auc` one row per (game, variant, seed) with
`auc_ratio_random_shifted` and `paac_above_random` (NaN ratio = undefined); `objects` the
Breakout object contrast per (run, step) with columns paddle, ball; `eval_returns` run name ->
final evaluation returns.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from mbpaac.config import RANDOM_SCORES
from mbpaac.report import metrics as M
from mbpaac.report.common import variant_with

SUPPORTED, NOT_SUPPORTED, UNTESTABLE = "supported", "not supported", "not testable at this scale"
VERDICTS = (SUPPORTED, NOT_SUPPORTED, UNTESTABLE)
VISIBLE = 0.5  # an object counts as reconstructed once its contrast exceeds this
RUNS_TEXT = {1: "one run", 2: "two runs"}


@dataclass
class Evidence:
    done: pd.DataFrame
    auc: pd.DataFrame | None = None
    objects: pd.DataFrame | None = None
    eval_returns: dict = field(default_factory=dict)
    pending: pd.DataFrame | None = None
    thesis: dict = field(default_factory=dict)   # the study's [thesis] table (its effects)


def _pending(ev: Evidence, variants=None, game: str | None = None) -> pd.DataFrame | None:
    """The study's runs not COMPLETED yet (of `variants`, on `game`)."""
    p = ev.pending
    if p is not None and variants is not None and "variant" in p:
        p = p[p["variant"].isin(list(variants))]
    if p is not None and game is not None and "game" in p:
        p = p[p["game"] == game]
    return p


def _so_far(ev: Evidence, variants=None, game: str | None = None) -> str:
    """'; provisional: ... not COMPLETED yet' for the pending runs (of `variants`, on
    `game`), else ''."""
    p = _pending(ev, variants, game)
    if p is None or p.empty:
        return ""
    return f"; provisional: {', '.join(p['name'])} not COMPLETED yet"


def _row(claim: str, verdict: str, evidence: str, runs: str | None = None) -> dict:
    """runs: how little a verdict rests on ("one run a side"), said in the verdict itself."""
    assert verdict in VERDICTS
    return {"claim": claim, "verdict": verdict + (f" ({runs})" if runs else ""),
            "evidence": evidence}


def _few(n: int, pairs, names=None) -> str:
    """'one run a side', and where only some games are that thin, on which: pairs are the
    (a, b) sides (game -> per-seed values; b None for a one-sided claim) of the claim's
    comparisons; a game counts its fewer runs of the two sides. With `names` (each pair's
    two labels), a side with more runs is not called thin: 'one run of AL, DL'."""
    counts: dict[str, int] = {}
    thin_sides: set[str] = set()
    for i, (a, b) in enumerate(pairs):
        common = M.runs_per_task(a, b)
        for g, k in common.items():
            counts[g] = min(counts.get(g, k), k)
        for side, name in zip((a, b), names[i] if names else ()):
            if common and min(len(side[g]) for g in common) == n:
                thin_sides.add(name)
    thin = [g for g, k in counts.items() if k == n]
    where = f" on {', '.join(thin)}" if thin and len(thin) < len(counts) else ""
    every = {name for pair in names for name in pair} if names else set()
    who = (f" of {', '.join(sorted(thin_sides))}" if thin_sides and thin_sides != every
           else " a side")
    return f"{RUNS_TEXT.get(n, f'{n} runs')}{who}{where}"


def _by_interval(claim: str, d: float, lo: float, hi: float, n: int, text: str,
                 pairs=(), effect: float | None = None) -> dict:
    """A claim that a difference d is > 0 (95% interval over seeds, over games with
    Satterthwaite's degrees of freedom): supported when the interval lies above 0, not
    supported when below, or when it spans 0 but lies below the thesis's own `effect` (the
    effect the thesis reports is refuted: "not supported (the thesis's +0.111 excluded)"), else
    not testable; under RUNS_FOR_INTERVAL runs a side there is no interval and the verdict
    says how many (and on which games, of the `pairs` compared, where only some are thin)."""
    if n < M.RUNS_FOR_INTERVAL:
        return _row(claim, UNTESTABLE, text + ": no interval from so few runs", _few(n, pairs))
    text += f" [95% CI {lo:+.3f}, {hi:+.3f}]"
    if lo > 0:
        return _row(claim, SUPPORTED, text)
    if hi < 0:
        return _row(claim, NOT_SUPPORTED, text)
    if effect is not None and effect > 0 and hi < effect:
        return _row(claim, NOT_SUPPORTED, text + f": the interval spans 0 and lies below the "
                    f"thesis's {effect:+.3f}", f"the thesis's {effect:+.3f} excluded")
    return _row(claim, UNTESTABLE, text + ": the interval spans 0")


def thesis_gain(ev: Evidence, variant: str, over: str = "all_games") -> float | None:
    """The thesis's Table 6.1 AUC gain of `variant` (ratio - 1), or None where it has none."""
    ratio = ev.thesis.get("auc_ratio", {}).get(over, {}).get(variant)
    return None if ratio is None else float(ratio) - 1


def _ratios(ev: Evidence) -> dict[str, dict[str, np.ndarray]]:
    """variant -> game -> per-seed random-shifted AUC ratios (NaN = undefined)."""
    if ev.auc is None or ev.auc.empty:
        return {}
    a = ev.auc.reset_index() if "variant" not in ev.auc else ev.auc
    return {v: {game: gg["auc_ratio_random_shifted"].to_numpy(float)
                for game, gg in g.groupby("game")} for v, g in a.groupby("variant")}


def _defined(by_game: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], list[str]]:
    """The games whose ratio is defined (no PAAC seed at random level), and the others: a
    claim over games leaves those out, as Table 6.1's average rows do, and says which."""
    kept = {g: r for g, r in by_game.items() if len(r) and not np.isnan(r).any()}
    return kept, sorted(set(by_game) - set(kept))


def _left_out(games: list[str]) -> str:
    return (f"; {', '.join(games)} left out (ratio undefined: PAAC at random level)"
            if games else "")


def _unrun(ev: Evidence, have, game: str | None = None, exclude=()) -> list[str]:
    """The study's variants (on `game`) with no COMPLETED run yet among `have`: rivals a
    claim that one method beats all the others has not met yet."""
    p = _pending(ev, game=game)
    if p is None or "variant" not in p:
        return []
    return sorted(set(p["variant"]) - set(have) - set(exclude))


def _games(by_game: dict) -> str:
    return f"{len(by_game)} game{'s' if len(by_game) > 1 else ''}"


def bonus_matches_paac(ev: Evidence) -> list[dict]:
    """6.4: every bonus at least matches PAAC's AUC (Table 6.1: all ratios >= 1), read as
    ratio - 1 > 0 with a 95% interval over seeds (stratified over games)."""
    claim = "6.4: {v}'s AUC at least matches PAAC's (ratio >= 1)"
    per_game = "6.4: {v}'s AUC at least matches PAAC's on {g} (ratio >= 1)"
    rows = []
    for v, by_game in _ratios(ev).items():
        by_game, dropped = _defined(by_game)
        if not by_game:
            rows.append(_row(claim.format(v=v), UNTESTABLE, "AUC ratio undefined: PAAC's "
                             "returns are not clearly above random over the span"))
            continue
        so_far = _so_far(ev, [v, variant_with(ev.done, "none")])
        rows.append(_ratio_row(claim.format(v=v), by_game, dropped, thesis_gain(ev, v), so_far))
        # each game on its own, where it has seeds enough for an interval: the thesis gives
        # only the average, so its average gain is the effect a game is held to
        if len(by_game) > 1:
            rows += [_ratio_row(per_game.format(v=v, g=g), {g: x}, [], thesis_gain(ev, v),
                                so_far) for g, x in by_game.items()
                     if len(x) >= M.RUNS_FOR_INTERVAL]
    return rows


def _ratio_row(claim: str, by_game: dict, dropped: list, effect: float | None,
               so_far: str) -> dict:
    r = np.concatenate(list(by_game.values()))
    minus_one = {g: x - 1 for g, x in by_game.items()}
    d, lo, hi, n = M.difference_with_ci(minus_one)
    spread = f" (runs {r.min():.3f}..{r.max():.3f})" if len(r) > 1 else ""
    se = M.standard_error(minus_one)
    text = (f"ratio {1 + d:.3f} over {_games(by_game)}{spread}{_left_out(dropped)}; "
            f"ratio - 1 = {d:+.3f}" + (f" (SE {se:.3f})" if np.isfinite(se) else ""))
    row = _by_interval(claim, d, lo, hi, n, text, [(by_game, None)], effect)
    row["evidence"] += so_far
    return row


def _lead(claim: str, mine: str, values: dict[str, dict[str, np.ndarray]], fmt: str,
          so_far: str, unrun: list[str] = ()) -> dict:
    """`mine` beats every other variant: values variant -> game -> per-seed values. Supported
    when every gap's interval lies above 0 and no rival is `unrun` (none of its runs done
    yet), not supported when one lies below (a rival clearly ahead: this needs only that
    rival's interval, not every rival's), else not testable; the fewest runs a side decide
    whether there is an interval, and the verdict names the sides that thin."""
    # the methods' means over the games every one has run, as each gap is over the games its
    # pair has in common: a mean over four games beside one over Pong alone would mislead
    games = {v: {t for t, x in g.items() if len(x)} for v, g in values.items()}
    common = sorted(set.intersection(*games.values()))
    means = {v: float(np.mean([values[v][t].mean() for t in common])) if common else np.nan
             for v in values}
    text = ", ".join(f"{v} {fmt.format(m)}" for v, m in sorted(means.items(), key=lambda x: -x[1]))
    if set.union(*games.values()) != set(common):
        text += (f" (means on {', '.join(common)}, the games every method has run)" if common
                 else " (no game that every method has run)")
    gaps = {v: M.difference_with_ci(values[mine], values[v]) for v in values if v != mine}
    n = min(g[3] for g in gaps.values())
    below = [v for v, g in gaps.items() if g[2] < 0]   # clearly ahead (an interval: enough runs)
    rival = min(below or gaps, key=lambda v: gaps[v][0])  # the one most ahead, or the closest
    d, lo, hi, _ = gaps[rival]
    shared = sorted(games[mine] & games[rival])   # the games this gap is over
    text += f"; {mine} - {rival} = {d:+.3f}" + (f" (on {', '.join(shared)})"
                                                 if shared != common else "")
    if below:  # one rival clearly ahead refutes "best of all", however thin the others are
        return _row(claim, NOT_SUPPORTED, text + f" [95% CI {lo:+.3f}, {hi:+.3f}]: "
                    f"{', '.join(below)} clearly ahead" + so_far)
    thin = (_few(n, [(values[mine], values[v]) for v in gaps], [(mine, v) for v in gaps])
            if n < M.RUNS_FOR_INTERVAL else None)
    runs = np.concatenate([x for g in values.values() for x in g.values()])
    if np.ptp(runs) == 0:  # all tie (Montezuma at 1M): a zero-width interval at 0 says no more
        return _row(claim, UNTESTABLE, text + f": every run of every method scores "
                    f"{fmt.format(runs[0])}, nothing tells them apart" + so_far, thin)
    if thin:
        if gaps[rival][3] >= M.RUNS_FOR_INTERVAL:  # the gap that decides has its interval: show it
            few = sorted(v for v, g in gaps.items() if g[3] < M.RUNS_FOR_INTERVAL)
            text += (f" [95% CI {lo:+.3f}, {hi:+.3f}]" + (": the interval spans 0" if lo <= 0
                     else "") + f"; no interval against {', '.join(few)} from so few runs")
        else:
            text += ": no interval from so few runs"
        return _row(claim, UNTESTABLE, text + so_far, thin)
    text += f" [95% CI {lo:+.3f}, {hi:+.3f}]"
    if all(g[1] > 0 for g in gaps.values()):
        if unrun:  # ahead of every rival run so far; "best of all" waits for the others
            return _row(claim, UNTESTABLE, text + f": ahead of {', '.join(sorted(gaps))}, "
                        "the rivals run so far" + so_far, f"{', '.join(unrun)} not run yet")
        return _row(claim, SUPPORTED, text + so_far)
    return _row(claim, UNTESTABLE, text + ": an interval spans 0" + so_far)


def du_best(ev: Evidence) -> list[dict]:
    """6.4: DU has the best AUC ratio of the bonuses (Table 6.1: 1.111)."""
    claim = "6.4: DU has the best AUC ratio of the bonuses"
    split, du = {v: _defined(g) for v, g in _ratios(ev).items()}, variant_with(ev.done, "du")
    dropped = _left_out(sorted({g for _, d in split.values() for g in d}))
    ratios = {v: g for v, (g, _) in split.items() if g}
    if du not in ratios or len(ratios) < 2:
        return [_row(claim, UNTESTABLE, "needs DU and another bonus with defined AUC ratios"
                     + dropped + _so_far(ev))]
    unrun = _unrun(ev, ratios, exclude=[variant_with(ev.done, "none")])
    return [_lead(claim, du, ratios, "{:.3f}", dropped + _so_far(ev), unrun)]


def du_best_final(ev: Evidence) -> list[dict]:
    """6.4 (Table 6.2): DU's final score beats every other method's. The evidence gives the
    best run of each method as the thesis's table does; the verdict compares the methods'
    mean final evaluations over seeds (a 95% interval of each gap)."""
    rows = []
    if ev.done.empty or "variant" not in ev.done:
        return [_row("6.4: DU's final score is the best of all methods (Table 6.2)", UNTESTABLE,
                     "no COMPLETED runs" + _so_far(ev))]
    du = variant_with(ev.done, "du")
    for game, g in ev.done.groupby("game"):
        claim = f"6.4: DU's final score is the best of all methods on {game} (Table 6.2)"
        finals: dict[str, list[float]] = {}       # variant -> each run's mean evaluation
        for _, r in g.iterrows():
            x = np.asarray(ev.eval_returns.get(r["name"], []), float)
            if len(x):
                finals.setdefault(r["variant"], []).append(float(x.mean()))
        if du not in finals or len(finals) < 2:
            rows.append(_row(claim, UNTESTABLE, "needs DU and another method with final "
                             "evaluations" + _so_far(ev, game=game)))
            continue
        best = ", ".join(f"{v} {max(x):.2f}" for v, x in
                         sorted(finals.items(), key=lambda kv: -max(kv[1])))
        values = {v: {game: np.asarray(x)} for v, x in finals.items()}
        row = _lead(claim, du, values, "{:.2f}", _so_far(ev, game=game),
                    _unrun(ev, finals, game=game))
        row["evidence"] = f"best runs: {best}; means over seeds: " + row["evidence"]
        rows.append(row)
    return rows


def beats_random(ev: Evidence) -> list[dict]:
    """6.4.3: with no extrinsic reward, DL and DU still score above random (95% t-interval
    over the final evaluation's episodes above the thesis's random score). One row per run."""
    rows = []
    for _, r in ev.done.iterrows():
        game, returns = r["game"], np.asarray(ev.eval_returns.get(r["name"], []), float)
        claim = f"6.4.3: {r['variant']} without game reward beats random on {game}"
        rand = RANDOM_SCORES.get(game)
        if rand is None or len(returns) < 2:
            rows.append(_row(claim, UNTESTABLE, f"{len(returns)} evaluation episodes",
                             "one run"))
            continue
        m, lo, hi = M.mean_with_ci(returns)
        text = (f"mean {m:.2f} [95% CI {lo:.2f}, {hi:.2f}] over {len(returns)} episodes of "
                f"{r['name']} vs random {rand}")
        rows.append(_row(claim, SUPPORTED if lo > rand else NOT_SUPPORTED, text, "one run"))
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
    """6.1: the CD autoencoder reconstructs the paddle by ~200k steps. One row per CD run."""
    claim, rows = "6.1: CD reconstructs the paddle by 200k steps", []
    for run in _runs_where(ev, "ae_arch", "cd"):
        first, last = _first_visible(ev, run, "paddle")
        if last is None:
            rows.append(_row(claim, UNTESTABLE, f"{run}: no reconstruction samples", "one run"))
        elif first is not None:
            rows.append(_row(claim, SUPPORTED if first <= 200_000 else NOT_SUPPORTED,
                             f"{run}: paddle contrast > {VISIBLE} first at {first:,}", "one run"))
        elif last < 200_000:
            rows.append(_row(claim, UNTESTABLE, f"{run}: samples end at {last:,} < 200k",
                             "one run"))
        else:
            rows.append(_row(claim, NOT_SUPPORTED, f"{run}: paddle never above {VISIBLE} "
                             f"(samples to {last:,})", "one run"))
    return rows or [_row(claim, UNTESTABLE, "no CD run")]


def _contrast_at(ev: Evidence, run: str, step: int) -> tuple[float, int] | None:
    """Mean of paddle and ball contrast at the sample nearest `step`, and that step."""
    if ev.objects is None or run not in ev.objects.index.get_level_values("run"):
        return None
    s = ev.objects.loc[run]
    near = int(s.index[np.argmin(np.abs(s.index.to_numpy() - step))])
    return float(np.nanmean(s.loc[near, ["paddle", "ball"]].to_numpy(float))), near


def cd_best(ev: Evidence) -> list[dict]:
    """6.1: CD captures Breakout's moving objects best of the four architectures (mean of
    paddle and ball contrast at the last sample all runs have, per run; gaps over seeds)."""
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
    if step < 200_000:
        return [_row(claim, UNTESTABLE, f"samples end at {step:,} (< 200k, before the thesis "
                     "saw any object)")]
    per_arch: dict[str, list[float]] = {}
    for run, (arch, _) in last.items():
        c = _contrast_at(ev, run, step)[0]
        if not np.isnan(c):
            per_arch.setdefault(arch, []).append(c)
    if "cd" not in per_arch or len(per_arch) < 2:
        return [_row(claim, UNTESTABLE, f"at {step:,}: no contrast for CD or its rivals")]
    values = {a: {"Breakout": np.asarray(c)} for a, c in per_arch.items()}
    row = _lead(claim, "cd", values, "{:.2f}", _so_far(ev))
    row["evidence"] = f"at {step:,}: " + row["evidence"]
    return [row]


def _attention_sides(ev: Evidence) -> tuple[list[str], list[str]] | None:
    att, mse = _runs_where(ev, "attention_loss", True), _runs_where(ev, "attention_loss", False)
    return (att, mse) if att and mse else None


def ball_earlier_with_attention(ev: Evidence) -> list[dict]:
    """6.2: with the attention loss the ball appears earlier (thesis 1,884k vs 2,028k). A run
    that never shows the ball counts its last sample's step (a lower bound of when it would)."""
    claim = "6.2: the ball is reconstructed earlier with the attention loss"
    sides = _attention_sides(ev)
    if sides is None:
        return [_row(claim, UNTESTABLE, "needs an attention and a plain-MSE run")]
    firsts = [[_first_visible(ev, r, "ball") for r in runs] for runs in sides]
    if any(last is None for side in firsts for _, last in side):
        return [_row(claim, UNTESTABLE, "no reconstruction samples")]
    fmt = lambda f, last: f"{f:,}" if f is not None else f"never (to {last:,})"  # noqa: E731
    text = (f"ball contrast > {VISIBLE} first at: attention "
            + ", ".join(fmt(f, la) for f, la in firsts[0]) + "; MSE "
            + ", ".join(fmt(f, la) for f, la in firsts[1]))
    if all(f is None for side in firsts for f, _ in side):
        return [_row(claim, UNTESTABLE, text + ": the ball is in no reconstruction yet"
                     + _so_far(ev))]
    step = [np.asarray([f if f is not None else la for f, la in side], float) for side in firsts]
    d, lo, hi, n = M.difference_with_ci({"Breakout": step[1]}, {"Breakout": step[0]})
    row = _by_interval(claim, d, lo, hi, n, text + f"; MSE - attention = {d:+,.0f} steps")
    row["evidence"] += _so_far(ev)
    return [row]


FIG_6_2_STEPS = {205_000: "~205k", 2_000_000: "~2M"}  # Fig. 6.2's reconstructions: ~205k, ~2M steps


def _contrast_over_run(ev: Evidence, run: str, upto: int) -> dict[str, float]:
    """The run's contrast of 'paddle', 'ball' and their 'mean', each averaged over its
    samples up to `upto` (trapezoid over the sample steps, so each sample weighs as the steps
    it stands for; a sample with the object out of view is skipped)."""
    s = ev.objects.loc[run]
    s = s[s.index <= upto][["paddle", "ball"]].astype(float)
    s = s.assign(mean=s.mean(axis=1))

    def average(x: pd.Series) -> float:
        x = x.dropna()
        if len(x) < 2:
            return float(x.iloc[0]) if len(x) else float("nan")
        steps = x.index.to_numpy(float)
        return float(np.trapezoid(x.to_numpy(), steps) / (steps[-1] - steps[0]))

    return {k: average(s[k]) for k in s}


def sharper_with_attention(ev: Evidence) -> list[dict]:
    """6.2: the attention loss gives sharper reconstructions (Fig. 6.2, at ~205k and ~2M
    steps). Decided on each run's objects' contrast over the whole run: the mean of paddle
    and ball contrast averaged over its samples up to the last step every run has,
    attention minus MSE over seeds; the evidence adds the samples nearest Fig. 6.2's steps."""
    claim = "6.2: sharper reconstructions with the attention loss (objects' contrast over the run)"
    sides = _attention_sides(ev)
    if sides is None:
        return [_row(claim, UNTESTABLE, "needs an attention and a plain-MSE run")]
    runs = [r for side in sides for r in side]
    if ev.objects is None or any(r not in ev.objects.index.get_level_values("run") for r in runs):
        return [_row(claim, UNTESTABLE, "no reconstruction samples")]
    upto = min(int(ev.objects.loc[r].index.max()) for r in runs)
    if upto < 150_000:
        return [_row(claim, UNTESTABLE, f"samples end at {upto:,}, before ~205k")]
    over = [[_contrast_over_run(ev, r, upto) for r in side] for side in sides]

    def label(o: dict[str, float]) -> str:
        return f"{o['mean']:.2f} (paddle {o['paddle']:.2f}, ball {o['ball']:.2f})"

    text = (f"mean paddle/ball contrast over the samples to {upto:,} steps: attention "
            + ", ".join(label(o) for o in over[0]) + "; MSE "
            + ", ".join(label(o) for o in over[1]))
    for step, name in ((s, n) for s, n in FIG_6_2_STEPS.items() if s <= upto * 1.05):
        at = [[_contrast_at(ev, r, step) for r in side] for side in sides]
        text += (f"; nearest {name}: attention "
                 + ", ".join(f"{a:.2f} (at {s:,})" for a, s in at[0]) + ", MSE "
                 + ", ".join(f"{a:.2f} (at {s:,})" for a, s in at[1]))
    c = [np.asarray([o["mean"] for o in side]) for side in over]
    d, lo, hi, n = M.difference_with_ci({"Breakout": c[0]}, {"Breakout": c[1]})
    row = _by_interval(claim, d, lo, hi, n, text + f"; over the run attention - MSE = {d:+.2f}")
    row["evidence"] += _so_far(ev)
    return [row]


# The thesis claims an Atari report can check, each the name of its function above (a name
# without its function fails at import)
ATARI_CLAIMS = ("bonus_matches_paac", "du_best", "du_best_final", "beats_random",
                "paddle_by_200k", "cd_best", "ball_earlier_with_attention",
                "sharper_with_attention")
CLAIMS = {name: globals()[name] for name in ATARI_CLAIMS}


def check(names: list[str], ev: Evidence) -> pd.DataFrame:
    """The claims `names`, in order: one row per checked statement."""
    rows = [row for name in names for row in CLAIMS[name](ev)]
    return pd.DataFrame(rows, columns=["claim", "verdict", "evidence"])


def verdict_counts(table: pd.DataFrame) -> str:
    """'2 supported, 1 not testable at this scale (one run a side)': each verdict, qualified
    ones apart, in VERDICTS order (then by qualifier)."""
    order = lambda v: (next(i for i, b in enumerate(VERDICTS) if v.startswith(b)), v)  # noqa: E731
    counts = table["verdict"].value_counts()
    return ", ".join(f"{counts[v]} {v}" for v in sorted(counts.index, key=order))
