"""The thesis's Atari claims as checks, each a plain function of the report's tables and of its
entry in the study's claims register; it returns rows (claim, verdict, test, n, comparator,
evidence). No plotting, no I/O.

The register (`[[claims]]` in a study file) states each claim as the thesis does: an `id`, the
`check` below that tests it, its `source` (section, table or figure), the thesis's sentence
(`quote`), the `quantity` as the thesis computes it, and the check's own settings (CHECKS
names them: the comparator row, the methods). A report checks the registered claims only, and
every verdict names its claim; a per-game AUC ratio, for which the thesis gives no number, is
a measurement (`measurements`), never a verdict.

Verdicts (VERDICTS; docs/statistics.md defines them once):
- supported: the 95% interval over seeds lies on the thesis's side of parity;
- contradicted: it lies on the other side (it excludes the thesis's direction);
- the thesis's size excluded: it spans parity but lies below the thesis's own effect;
- not testable: anything else, with the reason in the verdict: "(one run a side)", "(the
  interval spans 0)", "(the paired and unpaired intervals disagree)", "(AL not run yet)".
Seeds are the unit: a claim rests on runs, never on one run's episodes or samples, and one
run gives "not testable (one run)" whatever its episodes say (they stay in the evidence).
The study's `[design] paired` decides which interval of an AUC comparison is the primary one
(seed k of a bonus against seed k of PAAC, or the two sides' runs unpaired); the other is
printed beside it, and where the two give different verdicts the claim is not decided.

Inputs (`Evidence`): `done` one row per COMPLETED run (variant, game, seed, name, cfg.*,
res.*, dir); `pending` the study's other runs; `run_auc` one row per run (game, variant, seed,
auc: its mean return above random over its game's common span, the trapezoid AUC per step)
with `defined` (PAAC clearly above random on that game); `objects` the Breakout object
contrast per (run, step); `eval_returns` run name -> final evaluation returns.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

from mbpaac.config import RANDOM_SCORES
from mbpaac.report import metrics as M
from mbpaac.report.common import variant_with

SUPPORTED, CONTRADICTED = "supported", "contradicted"
SIZE_EXCLUDED, UNTESTABLE = "the thesis's size excluded", "not testable"
VERDICTS = (SUPPORTED, CONTRADICTED, SIZE_EXCLUDED, UNTESTABLE)
VISIBLE = 0.5  # an object counts as reconstructed once its contrast exceeds this
RUNS_TEXT = {1: "one run", 2: "two runs"}
MONTEZUMA = "MontezumaRevenge"
COLUMNS = ["id", "claim", "verdict", "test", "n", "comparator", "evidence"]

# The tests, named as a verdict names them
T_RATIO = "ratio of mean AUCs, delta-method t (Satterthwaite df)"
T_RATIO_ONE = "Welch t on the runs' log AUCs"
T_PAIRED = "t on seed-paired log AUC ratios"
T_PAIRED_GAP = "t on seed-paired ratio gaps"
T_WELCH = "Welch t over seeds"
T_ONE = "one-sample t over seeds"
T_SIGN = "one-sided sign test over seeds"


@dataclass
class Evidence:
    done: pd.DataFrame
    run_auc: pd.DataFrame | None = None
    objects: pd.DataFrame | None = None
    eval_returns: dict = field(default_factory=dict)
    pending: pd.DataFrame | None = None
    thesis: dict = field(default_factory=dict)   # the study's [thesis] table (its effects)
    paired: bool = False                         # the study's [design] paired
    confidence: float = 0.95                     # of every interval (a planned look's: lower)


def _where(frame: pd.DataFrame, key: str, value) -> pd.DataFrame:
    """The rows of a run table (done or pending) whose config `key` is `value`; none when the
    table has no such key."""
    col = f"cfg.{key}"
    return frame[frame[col] == value] if col in frame else frame.iloc[0:0]


def _pending(ev: Evidence, variants=None, game: str | None = None,
             where: tuple[str, object] | None = None) -> pd.DataFrame | None:
    """The study's runs not COMPLETED yet (of `variants`, on `game`, with config key
    where[0] set to where[1])."""
    p = ev.pending
    if p is not None and variants is not None and "variant" in p:
        p = p[p["variant"].isin(list(variants))]
    if p is not None and game is not None and "game" in p:
        p = p[p["game"] == game]
    if p is not None and where is not None:
        p = _where(p, *where)
    return p


def _so_far(ev: Evidence, variants=None, game: str | None = None,
            where: tuple[str, object] | None = None) -> str:
    """'; provisional: ... not COMPLETED yet' for the pending runs (of `variants`, on
    `game`, with config `where`), else ''."""
    p = _pending(ev, variants, game, where)
    if p is None or p.empty:
        return ""
    return f"; provisional: {', '.join(p['name'])} not COMPLETED yet"


def _row(spec: dict, claim: str, verdict: str, evidence: str, why: str | None = None,
         test: str = "-", n="-", comparator: str = "-") -> dict:
    """why: what a verdict rests on or lacks ("one run a side"), said in the verdict itself."""
    assert verdict in VERDICTS
    return {"id": spec.get("id", "-"), "claim": claim,
            "verdict": verdict + (f" ({why})" if why else ""), "test": test, "n": str(n),
            "comparator": comparator, "evidence": evidence}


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


def _ci(confidence: float) -> str:
    """'95% CI', '98.33% CI': the level an interval was computed at."""
    return f"{confidence * 100:.4g}% CI"


def _judge(lo: float, hi: float, effect: float | None = None) -> tuple[str, str | None]:
    """(verdict, why) of a difference whose thesis direction is > 0, from its interval."""
    if lo > 0:
        return SUPPORTED, None
    if hi < 0:
        return CONTRADICTED, None
    if effect is not None and effect > 0 and hi < effect:
        return SIZE_EXCLUDED, None
    return UNTESTABLE, "the interval spans 0"


def _by_interval(spec: dict, claim: str, d: float, lo: float, hi: float, n: int, text: str,
                 pairs=(), effect: float | None = None, test: str = T_WELCH,
                 comparator: str = "-", confidence: float = 0.95) -> dict:
    """A claim that a difference d is > 0, decided by its 95% interval over seeds (_judge);
    under RUNS_FOR_INTERVAL runs a side there is no interval and the verdict says how many
    (and on which games, of the `pairs` compared, where only some are thin)."""
    if n < M.RUNS_FOR_INTERVAL:
        return _row(spec, claim, UNTESTABLE, text + ": no interval from so few runs",
                    _few(n, pairs) if pairs else RUNS_TEXT.get(n, f"{n} runs"), test, n,
                    comparator)
    text += f" [{_ci(confidence)} {lo:+.3f}, {hi:+.3f}]"
    verdict, why = _judge(lo, hi, effect)
    if verdict == SIZE_EXCLUDED:
        text += f": the interval spans 0 and lies below the thesis's {effect:+.3f}"
    elif why:
        text += ": " + why
    return _row(spec, claim, verdict, text, why, test, n, comparator)


def _both(spec: dict, claim: str, primary: tuple, other: tuple | None, text: str,
          effect: float | None, comparator: str, pairs, paired: bool,
          tests: tuple[str, str], confidence: float = 0.95) -> dict:
    """A comparison decided by the design's primary interval (paired or unpaired), the other
    printed beside it; where both have intervals and their verdicts differ, not decided."""
    d, lo, hi, n = primary
    test_primary, test_other = tests if not paired else tests[::-1]
    text += f" = {d:+.3f}, {'paired' if paired else 'unpaired'} (primary)"
    row = _by_interval(spec, claim, d, lo, hi, n, text, pairs, effect, test_primary,
                       comparator, confidence)
    if other is None or not np.isfinite(other[1]):
        row["evidence"] += (f"; {'unpaired' if paired else 'paired'}: none"
                            + (" (the sides' seeds differ)" if other is None else
                               " (too few pairs, or a run at or below random)"))
        return row
    od, olo, ohi, on = other
    row["evidence"] += (f"; {'unpaired' if paired else 'paired'} ({test_other}) "
                        f"{od:+.3f} [{_ci(confidence)} {olo:+.3f}, {ohi:+.3f}] over {on} "
                        "a side")
    if n >= M.RUNS_FOR_INTERVAL:
        mine, theirs = _judge(lo, hi, effect)[0], _judge(olo, ohi, effect)[0]
        if mine != theirs:
            row["verdict"] = f"{UNTESTABLE} (the paired and unpaired intervals disagree)"
            first, second = ("paired", "unpaired") if paired else ("unpaired", "paired")
            row["evidence"] += f": {mine} {first}, {theirs} {second}"
    return row


# --- the AUC claims of 6.4.1 ------------------------------------------------------------------
def _label(ev: Evidence, bonus: str) -> str | None:
    return variant_with(ev.done, bonus)


def _aucs(ev: Evidence, variant: str | None, games) -> dict[str, pd.Series]:
    """game -> the variant's runs' AUCs (index: seed), on the defined `games` it has run."""
    if variant is None or ev.run_auc is None or ev.run_auc.empty:
        return {}
    a = ev.run_auc[(ev.run_auc["variant"] == variant) & ev.run_auc["game"].isin(list(games))]
    return {g: x.set_index("seed")["auc"].sort_index() for g, x in a.groupby("game")}


def _study_games(ev: Evidence) -> list[str]:
    frames = [f for f in (ev.done, ev.pending) if f is not None and "game" in f]
    return list(dict.fromkeys(g for f in frames for g in f["game"]))


def _undefined(ev: Evidence, games) -> list[str]:
    """The games (of those run) whose ratio is undefined: PAAC not clearly above random."""
    if ev.run_auc is None or ev.run_auc.empty:
        return sorted(games)
    d = ev.run_auc.groupby("game")["defined"].all()
    return sorted(g for g in games if g in d.index and not d[g])


def _arrays(by_game: dict[str, pd.Series]) -> dict[str, np.ndarray]:
    return {g: s.to_numpy(float) for g, s in by_game.items()}


def _paired(a: dict[str, pd.Series], base: dict[str, pd.Series], b=None):
    """The seeds every side has, per game: (a, base[, b]) game -> arrays aligned by seed
    (games where a side lacks the seeds are left out), or None where no game has a seed that
    every side ran (no pairing without the same seeds)."""
    sides_of = (a, base) + ((b,) if b is not None else ())
    out = [{} for _ in sides_of]
    for g in a:
        sides = [s.get(g) for s in sides_of]
        if any(s is None for s in sides):
            continue
        seeds = sorted(set.intersection(*[set(s.index) for s in sides]))
        if not seeds:
            continue
        for o, s in zip(out, sides):
            o[g] = s.loc[seeds].to_numpy(float)
    return out if out[0] else None


def _thesis_ratio(ev: Evidence, row: str, bonus: str) -> float | None:
    r = ev.thesis.get("auc_ratio", {}).get(row, {}).get(bonus.upper())
    return None if r is None else float(r)


ROW_NAMES = {"all_games": "All 5 games", "without_montezuma": "All, except Montezuma's Revenge"}


# The words of the rows a planner (report.power) plans too: one definition, so the power
# column finds each claim's row by its text
def raises_claim(spec: dict, name: str) -> str:
    row = ROW_NAMES[spec["comparator"]]
    return f"{spec['id']}: {name} raises the AUC ratio averaged over {row}"


def leads_claim(spec: dict, name: str, others: list[str]) -> str:
    return (f"{spec['id']}: {name} has a higher AUC ratio than "
            f"{', '.join(r.upper() for r in others)} ({ROW_NAMES[spec['comparator']]})")


def best_final_claim(spec: dict, name: str, game: str) -> str:
    return f"{spec['id']}: {name}'s final score is the best of all methods on {game}"


def _games_of(ev: Evidence, row: str) -> list[str]:
    games = _study_games(ev)
    return [g for g in games if g != MONTEZUMA] if row == "without_montezuma" else games


def _row_blocker(ev: Evidence, row: str, variants) -> str | None:
    """Why a claim over the row's games cannot be tested yet, or None: a game no COMPLETED
    run of `variants` or PAAC has ("not run yet"), one whose runs hold no AUC yet (too few
    episodes), or one whose ratio is undefined (PAAC at random level). The thesis's row
    averages all its games, so each must have a ratio."""
    games = _games_of(ev, row)
    paac = _label(ev, "none")
    done = ev.done if "variant" in ev.done else pd.DataFrame(columns=["variant", "game"])
    ran = {(v, g) for v, g in zip(done["variant"], done["game"])}
    missing = [g for g in games if any((v, g) not in ran for v in [paac, *variants])]
    if missing:
        return f"{', '.join(missing)} not run yet"
    no_auc = [g for g in games if any(not len(_aucs(ev, v, [g])) for v in [paac, *variants])]
    if no_auc:
        return f"no AUC yet on {', '.join(no_auc)} (too few episodes)"
    undefined = _undefined(ev, games)
    if undefined:
        return f"ratio undefined on {', '.join(undefined)}: PAAC at random level"
    return None


def raises_average(ev: Evidence, spec: dict) -> list[dict]:
    """Table 6.1: each bonus raises the average over the row's games of its AUC ratio to PAAC
    (ratio > 1), held to the thesis's ratio in that row. The row's every game must have a
    defined ratio: the thesis's row averages them all."""
    row, rows = spec["comparator"], []
    paac = _label(ev, "none")
    for bonus in spec["bonuses"]:
        v = _label(ev, bonus)
        name = v or bonus.upper()
        claim = raises_claim(spec, name)
        ref = _thesis_ratio(ev, row, bonus)
        comparator = f"Table 6.1 '{ROW_NAMES[row]}': {bonus.upper()} {ref}"
        if v is None or paac is None:
            rows.append(_row(spec, claim, UNTESTABLE, "no COMPLETED run of it or of PAAC"
                             + _so_far(ev), f"{name} not run yet", comparator=comparator))
            continue
        why = _row_blocker(ev, row, [v])
        if why:
            rows.append(_row(spec, claim, UNTESTABLE, "the thesis's row averages "
                             f"{len(_games_of(ev, row))} games" + _so_far(ev, [v, paac]),
                             why, comparator=comparator))
            continue
        games = _games_of(ev, row)
        a, base = _aucs(ev, v, games), _aucs(ev, paac, games)
        conf = ev.confidence
        unpaired = M.ratio_gap_with_ci(_arrays(a), _arrays(base), confidence=conf)
        pairs = _paired(a, base)
        paired = M.paired_log_ratio_with_ci(*pairs, confidence=conf) if pairs else None
        text = f"ratio {1 + unpaired[0]:.3f} over {len(games)} games (thesis {ref})"
        effect = None if ref is None else ref - 1
        primary, other = (paired, unpaired) if ev.paired else (unpaired, paired)
        if primary is None:
            primary, other = unpaired, None
        rows.append(_both(spec, claim, primary, other, text + "; ratio - 1", effect,
                          comparator, [(_arrays(a), _arrays(base))], ev.paired,
                          (T_RATIO, T_PAIRED), conf))
        rows[-1]["evidence"] += _so_far(ev, [v, paac])
    return rows


def leads_on_auc(ev: Evidence, spec: dict) -> list[dict]:
    """Table 6.1: each of `leaders` has a higher AUC ratio, averaged over the row's games,
    than each of `rivals` (one row per leader): supported when every gap's interval lies above
    0, contradicted when one lies below (a rival clearly ahead), else not testable."""
    row, rows = spec["comparator"], []
    paac = _label(ev, "none")
    rivals = spec["rivals"]
    for bonus in spec["leaders"]:
        mine = _label(ev, bonus)
        name = mine or bonus.upper()
        others = [r for r in rivals if r != bonus]
        claim = leads_claim(spec, name, others)
        ref = {b: _thesis_ratio(ev, row, b) for b in [bonus, *others]}
        comparator = f"Table 6.1 '{ROW_NAMES[row]}': " + ", ".join(
            f"{b.upper()} {r}" for b, r in ref.items())
        unrun = [r.upper() for r in others if _label(ev, r) is None]
        labels = [_label(ev, r) for r in others if _label(ev, r) is not None]
        if mine is None or paac is None or not labels:
            rows.append(_row(spec, claim, UNTESTABLE, "needs it, a rival and PAAC"
                             + _so_far(ev), f"{', '.join(unrun) or name} not run yet",
                             comparator=comparator))
            continue
        why = _row_blocker(ev, row, [mine, *labels])
        if why:
            rows.append(_row(spec, claim, UNTESTABLE, "the thesis's row averages "
                             f"{len(_games_of(ev, row))} games" + _so_far(ev), why,
                             comparator=comparator))
            continue
        games = _games_of(ev, row)
        base, a = _aucs(ev, paac, games), _aucs(ev, mine, games)
        gaps, lines = {}, []
        for label, rival in zip(labels, [r for r in others if _label(ev, r) is not None]):
            b = _aucs(ev, label, games)
            unpaired = M.ratio_gap_with_ci(_arrays(a), _arrays(base), _arrays(b),
                                           confidence=ev.confidence)
            pairs = _paired(a, base, b)
            paired = None
            if pairs:
                gap = {g: pairs[0][g] / pairs[1][g] - pairs[2][g] / pairs[1][g] for g in pairs[0]}
                paired = M.difference_with_ci(gap, confidence=ev.confidence)
            primary, other = (paired, unpaired) if ev.paired and paired else (unpaired, paired)
            effect = (None if ref[bonus] is None or ref[rival] is None
                      else ref[bonus] - ref[rival])
            gaps[label] = _both(spec, "", primary, other, f"{name} - {label}", effect,
                                comparator,
                                [(_arrays(a), _arrays(b))], ev.paired and bool(paired),
                                (T_RATIO, T_PAIRED_GAP), ev.confidence)
            gaps[label]["d"], gaps[label]["n_"] = primary[0], primary[3]
            lines.append(gaps[label]["evidence"])
        verdicts = {lab: g["verdict"] for lab, g in gaps.items()}
        n = min(g["n_"] for g in gaps.values())
        text = "; ".join(lines)
        behind = [lab for lab, v in verdicts.items() if v.startswith(CONTRADICTED)]
        if behind:
            verdict, why = CONTRADICTED, f"{', '.join(behind)} clearly ahead"
        elif unrun:
            verdict, why = UNTESTABLE, f"{', '.join(unrun)} not run yet"
        elif all(v == SUPPORTED for v in verdicts.values()):
            verdict, why = SUPPORTED, None
        elif any(v.startswith(SIZE_EXCLUDED) for v in verdicts.values()) and not any(
                v == UNTESTABLE + " (the paired and unpaired intervals disagree)"
                for v in verdicts.values()):
            verdict, why = SIZE_EXCLUDED, None
        elif n < M.RUNS_FOR_INTERVAL:
            verdict, why = UNTESTABLE, _few(n, [(_arrays(a), _arrays(_aucs(ev, lab, games)))
                                                for lab in labels],
                                            [(name, lab) for lab in labels])
        else:
            verdict, why = UNTESTABLE, "a gap's interval spans 0 or its two intervals disagree"
        rows.append(_row(spec, claim, verdict, text + _so_far(ev), why,
                         gaps[labels[0]]["test"], n, comparator))
    return rows


def measurements(ev: Evidence, bonuses=("al", "dl", "du", "bdu"),
                 confidence: float = 0.95) -> pd.DataFrame:
    """Per game and bonus, the AUC ratio to PAAC with both intervals: a measurement, not a
    verdict (the thesis gives no per-game ratio; Fig. 6.7 draws bars without numbers)."""
    rows, paac = [], _label(ev, "none")
    games = [g for g in _study_games(ev) if g not in _undefined(ev, _study_games(ev))]
    for bonus in bonuses:
        v = _label(ev, bonus)
        for g in games:
            a, base = _aucs(ev, v, [g]), _aucs(ev, paac, [g])
            if not a or not base:
                continue
            d, lo, hi, n = M.ratio_gap_with_ci(_arrays(a), _arrays(base), confidence=confidence)
            pairs = _paired(a, base)
            p = M.paired_log_ratio_with_ci(*pairs, confidence=confidence) if pairs else (
                np.nan, np.nan, np.nan, 0)
            rows.append({"game": g, "variant": v, "runs_a_side": n, "ratio": 1 + d,
                         "unpaired_low": 1 + lo, "unpaired_high": 1 + hi,
                         "paired_low": 1 + p[1], "paired_high": 1 + p[2]})
    cols = ["game", "variant", "runs_a_side", "ratio", "unpaired_low", "unpaired_high",
            "paired_low", "paired_high"]
    return pd.DataFrame(rows, columns=cols)


def mixed_per_game(ev: Evidence, spec: dict) -> list[dict]:
    """6.4.1: the bonuses improve data efficiency on some games and impair it on others:
    supported when at least one (bonus, game) ratio interval lies above 1 and one below, each
    at the Bonferroni level over the cells that have intervals (the claim picks from many);
    contradicted when every cell has one and all lie on the same side."""
    claim = f"{spec['id']}: the bonuses improve the AUC on some games and impair it on others"
    paac = _label(ev, "none")
    cells = measurements(ev, spec["bonuses"])
    ready = cells[cells["runs_a_side"] >= M.RUNS_FOR_INTERVAL]
    comparator = "Fig. 6.7 (bars without numbers)"
    if cells.empty:
        return [_row(spec, claim, UNTESTABLE, "no (bonus, game) cell with a defined ratio"
                     + _so_far(ev), "not run yet", comparator=comparator)]
    if ready.empty:
        return [_row(spec, claim, UNTESTABLE, f"{len(cells)} (bonus, game) cells, none with "
                     f"{M.RUNS_FOR_INTERVAL} runs a side" + _so_far(ev), "one run a side",
                     T_RATIO_ONE, 1, comparator)]
    m = len(ready)
    level = 1 - (1 - ev.confidence) / m
    adj = measurements(ev, spec["bonuses"], confidence=level)
    adj = adj[adj["runs_a_side"] >= M.RUNS_FOR_INTERVAL]
    lo_col, hi_col = (("paired_low", "paired_high") if ev.paired
                      else ("unpaired_low", "unpaired_high"))
    o_lo, o_hi = (("unpaired_low", "unpaired_high") if ev.paired
                  else ("paired_low", "paired_high"))
    up = adj[(adj[lo_col] > 1) & ~(adj[o_hi] < 1)]
    down = adj[(adj[hi_col] < 1) & ~(adj[o_lo] > 1)]
    fmt = lambda t: ", ".join(f"{r.variant} on {r.game} {r.ratio:.3f} [{r[lo_col]:.3f}, "  # noqa: E731
                              f"{r[hi_col]:.3f}]" for _, r in t.iterrows()) or "none"
    text = (f"{m} cells with an interval, each at {level:.2%} (Bonferroni over {m}); above 1: "
            f"{fmt(up)}; below 1: {fmt(down)}" + _so_far(ev, [paac]))
    n = int(ready["runs_a_side"].min())
    test = (T_PAIRED if ev.paired else T_RATIO_ONE) + ", Bonferroni"
    if len(up) and len(down):
        return [_row(spec, claim, SUPPORTED, text, None, test, n, comparator)]
    if len(ready) == len(cells) and (((adj[lo_col] > 1).all()) or (adj[hi_col] < 1).all()):
        return [_row(spec, claim, CONTRADICTED, text, None, test, n, comparator)]
    why = ("no cell clearly above 1 and another clearly below" if len(ready) == len(cells)
           else f"{len(cells) - len(ready)} of {len(cells)} cells have one run a side")
    return [_row(spec, claim, UNTESTABLE, text, why, test, n, comparator)]


# --- best of all methods ----------------------------------------------------------------------
def _lead(spec: dict, claim: str, mine: str, values: dict[str, dict[str, np.ndarray]],
          fmt: str, so_far: str, unrun: list[str] = (), comparator: str = "-",
          confidence: float = 0.95) -> dict:
    """`mine` beats every other variant: values variant -> game -> per-seed values. Supported
    when every gap's Welch interval lies above 0 and no rival is `unrun` (none of its runs
    done yet), contradicted when one lies below (a rival clearly ahead: this needs only that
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
    gaps = {v: M.difference_with_ci(values[mine], values[v], confidence)
            for v in values if v != mine}
    ci = _ci(confidence)
    n = min(g[3] for g in gaps.values())
    below = [v for v, g in gaps.items() if g[2] < 0]   # clearly ahead (an interval: enough runs)
    rival = min(below or gaps, key=lambda v: gaps[v][0])  # the one most ahead, or the closest
    d, lo, hi, _ = gaps[rival]
    shared = sorted(games[mine] & games[rival])   # the games this gap is over
    text += f"; {mine} - {rival} = {d:+.3f}" + (f" (on {', '.join(shared)})"
                                                 if shared != common else "")

    def row(verdict, evidence, why=None):
        return _row(spec, claim, verdict, evidence, why, T_WELCH, n, comparator)

    if below:  # one rival clearly ahead refutes "best of all", however thin the others are
        return row(CONTRADICTED, text + f" [{ci} {lo:+.3f}, {hi:+.3f}]: "
                   f"{', '.join(below)} clearly ahead" + so_far)
    thin = (_few(n, [(values[mine], values[v]) for v in gaps], [(mine, v) for v in gaps])
            if n < M.RUNS_FOR_INTERVAL else None)
    runs = np.concatenate([x for g in values.values() for x in g.values()])
    if np.ptp(runs) == 0:  # all tie (Montezuma at 1M): a zero-width interval at 0 says no more
        return row(UNTESTABLE, text + f": every run of every method scores "
                   f"{fmt.format(runs[0])}, nothing tells them apart" + so_far,
                   thin or "all tie")
    if thin:
        if gaps[rival][3] >= M.RUNS_FOR_INTERVAL:  # the gap that decides has its interval: show it
            few = sorted(v for v, g in gaps.items() if g[3] < M.RUNS_FOR_INTERVAL)
            text += (f" [{ci} {lo:+.3f}, {hi:+.3f}]" + (": the interval spans 0" if lo <= 0
                     else "") + f"; no interval against {', '.join(few)} from so few runs")
        else:
            text += ": no interval from so few runs"
        return row(UNTESTABLE, text + so_far, thin)
    text += f" [{ci} {lo:+.3f}, {hi:+.3f}]"
    if all(g[1] > 0 for g in gaps.values()):
        if unrun:  # ahead of every rival run so far; "best of all" waits for the others
            return row(UNTESTABLE, text + f": ahead of {', '.join(sorted(gaps))}, "
                       "the rivals run so far" + so_far, f"{', '.join(unrun)} not run yet")
        return row(SUPPORTED, text + so_far)
    return row(UNTESTABLE, text + so_far, "an interval spans 0")


def _unrun(ev: Evidence, have, game: str | None = None, exclude=()) -> list[str]:
    """The study's variants (on `game`) with no COMPLETED run yet among `have`: rivals a
    claim that one method beats all the others has not met yet."""
    p = _pending(ev, game=game)
    if p is None or "variant" not in p:
        return []
    return sorted(set(p["variant"]) - set(have) - set(exclude))


def _finals(ev: Evidence, g: pd.DataFrame) -> dict[str, list[float]]:
    """variant -> each COMPLETED run's mean final evaluation (in seed order)."""
    finals: dict[str, list[float]] = {}
    for _, r in (g.sort_values("seed") if "seed" in g else g).iterrows():
        x = np.asarray(ev.eval_returns.get(r["name"], []), float)
        if len(x):
            finals.setdefault(r["variant"], []).append(float(x.mean()))
    return finals


def best_final(ev: Evidence, spec: dict) -> list[dict]:
    """Table 6.2: the leader's final score beats every other method's, per game. The
    evidence gives the best run of each method as the thesis's table does (the best of two
    agents, each the mean of its evaluation episodes); the verdict compares the methods' mean
    final evaluations over seeds (a Welch interval of each gap, unpaired)."""
    rows, bonus = [], spec["leader"]
    if ev.done.empty or "variant" not in ev.done:
        return [_row(spec, f"{spec['id']}: {bonus.upper()}'s final score is the best of all "
                     "methods", UNTESTABLE, "no COMPLETED runs" + _so_far(ev), "not run yet")]
    mine = _label(ev, bonus)
    ref = ev.thesis.get("final_score", {})
    for game, g in ev.done.groupby("game"):
        claim = best_final_claim(spec, mine or bonus.upper(), game)
        t = ref.get(game, {})
        comparator = "Table 6.2: " + (", ".join(f"{k} {x}" for k, x in t.items()
                                                if k != "Random") or "-")
        finals = _finals(ev, g)
        if mine not in finals or len(finals) < 2:
            rows.append(_row(spec, claim, UNTESTABLE, f"needs {mine or bonus.upper()} and "
                             "another method with final evaluations" + _so_far(ev, game=game),
                             "no rival run yet" if mine in finals else
                             "no final evaluation" if mine in set(g["variant"]) else
                             "not run yet", comparator=comparator))
            continue
        best = ", ".join(f"{v} {max(x):.2f}" for v, x in
                         sorted(finals.items(), key=lambda kv: -max(kv[1])))
        values = {v: {game: np.asarray(x)} for v, x in finals.items()}
        row = _lead(spec, claim, mine, values, "{:.2f}", _so_far(ev, game=game),
                    _unrun(ev, finals, game=game), comparator, ev.confidence)
        row["evidence"] = f"best runs: {best}; means over seeds: " + row["evidence"]
        rows.append(row)
    return rows


def converges_prematurely(ev: Evidence, spec: dict) -> list[dict]:
    """Table 6.2: a bonus "generates premature convergence in multiple environments". The
    thesis names no measure; this check reads it as its final score lying below PAAC's
    (Welch interval over seeds below 0) on at least `at_least` games: supported when it does,
    contradicted when too few games remain where it could."""
    rows, paac = [], _label(ev, "none")
    k = int(spec.get("at_least", 2))
    for bonus in spec["bonuses"]:
        v = _label(ev, bonus)
        claim = (f"{spec['id']}: {v or bonus.upper()} ends below PAAC's final score on at least "
                 f"{k} games")
        comparator = "Table 6.2's final scores"
        if v is None or paac is None:
            rows.append(_row(spec, claim, UNTESTABLE, "no COMPLETED run of it or of PAAC",
                             f"{v or bonus.upper()} not run yet", comparator=comparator))
            continue
        below, open_, above, thin, lines = [], [], [], [], []
        for game, g in ev.done.groupby("game"):
            finals = _finals(ev, g)
            if v not in finals or paac not in finals:
                continue
            d, lo, hi, n = M.difference_with_ci({game: np.asarray(finals[v])},
                                                {game: np.asarray(finals[paac])},
                                                ev.confidence)
            if n < M.RUNS_FOR_INTERVAL:
                thin.append(game)
                lines.append(f"{game} {d:+.2f} (one run a side)")
                continue
            lines.append(f"{game} {d:+.2f} [{_ci(ev.confidence)} {lo:+.2f}, {hi:+.2f}]")
            (below if hi < 0 else above if lo > 0 else open_).append(game)
        text = f"{v} - PAAC final score: " + ("; ".join(lines) or "no game with both")
        games_total = len(_study_games(ev))
        could = len(below) + len(open_) + len(thin) + (games_total - len(lines))
        n = "-" if not lines else ("1" if thin and not (below or open_ or above) else "2+")
        if len(below) >= k:
            rows.append(_row(spec, claim, SUPPORTED, text, None, T_WELCH, n, comparator))
        elif could < k:
            rows.append(_row(spec, claim, CONTRADICTED, text, None, T_WELCH, n, comparator))
        else:
            why = ("one run a side" if thin and not (below or open_ or above) else
                   f"{len(below)} of {k} games clearly below so far")
            rows.append(_row(spec, claim, UNTESTABLE, text + _so_far(ev, [v, paac]), why,
                             T_WELCH, n, comparator))
    return rows


# --- 6.4.3 --------------------------------------------------------------------------------
def beats_random(ev: Evidence, spec: dict) -> list[dict]:
    """6.4.3: with no extrinsic reward, the bonus's agents still score above random: a
    one-sample t over runs (each run's mean final evaluation) above the thesis's random score.
    One row per variant and game; one run is not testable, whatever its episodes say (their
    interval stays in the evidence as a measurement)."""
    rows = []
    if ev.done.empty:
        return [_row(spec, f"{spec['id']}: beats random without game reward", UNTESTABLE,
                     "no COMPLETED run" + _so_far(ev), "not run yet")]
    for (variant, game), g in ev.done.groupby(["variant", "game"]):
        claim = f"{spec['id']}: {variant} without game reward beats random on {game}"
        rand = RANDOM_SCORES.get(game)
        comparator = f"random {rand} (the thesis's)"
        means = [float(np.mean(ev.eval_returns[r])) for r in g.sort_values("seed")["name"]
                 if len(ev.eval_returns.get(r, []))]
        if rand is None or not means:
            rows.append(_row(spec, claim, UNTESTABLE, "no final evaluation", "no run",
                             comparator=comparator))
            continue
        if len(means) < 2:
            name = g["name"].iloc[0]
            x = np.asarray(ev.eval_returns.get(name, []), float)
            m, lo, hi = M.mean_with_ci(x)
            text = (f"{name}: mean {m:.2f} over {len(x)} episodes" +
                    (f" (its episodes' 95% CI {lo:.2f}, {hi:.2f}: one run's noise, not a "
                     "method's)" if np.isfinite(lo) else ""))
            rows.append(_row(spec, claim, UNTESTABLE, text, "one run", T_ONE, 1, comparator))
            continue
        d, lo, hi, n = M.difference_with_ci({game: np.asarray(means) - rand},
                                            confidence=ev.confidence)
        text = (f"runs' mean final evaluation {np.mean(means):.2f} "
                f"(runs {min(means):.2f}..{max(means):.2f}) - random {rand} = {d:+.2f}")
        rows.append(_by_interval(spec, claim, d, lo, hi, n, text, test=T_ONE,
                                 comparator=comparator, confidence=ev.confidence))
    return rows


# --- reconstructions (6.1, 6.2) -----------------------------------------------------------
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
    """The COMPLETED runs' names with config `key` set to `value`."""
    return list(_where(ev.done, key, value)["name"])


def paddle_by(ev: Evidence, spec: dict) -> list[dict]:
    """6.1: the CD autoencoder reconstructs the paddle by `step` (200k). Over CD runs: each
    run's first step with the paddle's contrast above VISIBLE (a run that never shows it
    counts its last sample, a lower bound); supported when a one-sample t interval of that
    step lies before `step`, contradicted when after it. One run is not testable."""
    step = int(spec.get("step", 200_000))
    claim = f"{spec['id']}: CD reconstructs the paddle by {step // 1000}k steps"
    comparator = f"Fig. 6.1: the paddle in every architecture at {step // 1000}k"
    runs = _runs_where(ev, "ae_arch", "cd")
    so_far = _so_far(ev, where=("ae_arch", "cd"))  # only a CD run still to come counts here
    seen = {r: _first_visible(ev, r, "paddle") for r in runs}
    seen = {r: fl for r, fl in seen.items() if fl[1] is not None}
    if not seen:
        return [_row(spec, claim, UNTESTABLE, "no CD run with reconstruction samples" + so_far,
                     "no run", comparator=comparator)]
    text = "; ".join(f"{r}: paddle contrast > {VISIBLE} " + (f"first at {f:,}" if f is not None
                     else f"never (samples to {last:,})") for r, (f, last) in seen.items())
    if len(seen) < 2:
        (f, last), = seen.values()
        if f is None and last < step:
            text += f" < {step // 1000}k"
        return [_row(spec, claim, UNTESTABLE, text + so_far, "one run", T_ONE, 1, comparator)]
    firsts = np.asarray([f if f is not None else last for f, last in seen.values()], float)
    d, lo, hi, n = M.difference_with_ci({"Breakout": step - firsts},
                                        confidence=ev.confidence)
    scaled = (d / 1000, lo / 1000, hi / 1000)
    row = _by_interval(spec, claim, scaled[0], scaled[1], scaled[2], n,
                       text + f"; {step // 1000}k - first step, in thousands of steps: "
                       f"{scaled[0]:+.1f}",
                       test=T_ONE, comparator=comparator, confidence=ev.confidence)
    row["evidence"] += so_far
    return [row]


def _contrast_at(ev: Evidence, run: str, step: int) -> tuple[float, int] | None:
    """Mean of paddle and ball contrast at the sample nearest `step`, and that step."""
    if ev.objects is None or run not in ev.objects.index.get_level_values("run"):
        return None
    s = ev.objects.loc[run]
    near = int(s.index[np.argmin(np.abs(s.index.to_numpy() - step))])
    return float(np.nanmean(s.loc[near, ["paddle", "ball"]].to_numpy(float))), near


def cd_best(ev: Evidence, spec: dict) -> list[dict]:
    """6.1: CD captures Breakout's moving objects best of the four architectures (mean of
    paddle and ball contrast at the last sample all runs have, per run; gaps over seeds)."""
    claim = f"{spec['id']}: CD captures the moving objects best (paddle and ball contrast, last sample)"
    comparator = "Fig. 6.1: only CD shows the ball at 2M"
    if ev.objects is None or "cfg.ae_arch" not in ev.done:
        return [_row(spec, claim, UNTESTABLE, "no reconstruction samples", "no run",
                     comparator=comparator)]
    last = {}
    for _, r in ev.done.iterrows():
        if r["name"] in ev.objects.index.get_level_values("run"):
            last[r["name"]] = (r["cfg.ae_arch"], int(ev.objects.loc[r["name"]].index.max()))
    if len({a for a, _ in last.values()}) < 2 or "cd" not in {a for a, _ in last.values()}:
        return [_row(spec, claim, UNTESTABLE, "needs CD and another architecture" + _so_far(ev),
                     "not run yet", comparator=comparator)]
    step = min(s for _, s in last.values())
    if step < 200_000:
        return [_row(spec, claim, UNTESTABLE, f"samples end at {step:,} (< 200k, before the "
                     "thesis saw any object)", "too short", comparator=comparator)]
    per_arch: dict[str, list[float]] = {}
    for run, (arch, _) in last.items():
        c = _contrast_at(ev, run, step)[0]
        if not np.isnan(c):
            per_arch.setdefault(arch, []).append(c)
    if "cd" not in per_arch or len(per_arch) < 2:
        return [_row(spec, claim, UNTESTABLE, f"at {step:,}: no contrast for CD or its rivals",
                     "no contrast", comparator=comparator)]
    values = {a: {"Breakout": np.asarray(c)} for a, c in per_arch.items()}
    row = _lead(spec, claim, "cd", values, "{:.2f}", _so_far(ev), comparator=comparator,
                confidence=ev.confidence)
    row["evidence"] = f"at {step:,}: " + row["evidence"]
    return [row]


def _attention_sides(ev: Evidence) -> tuple[list[str], list[str]] | None:
    att, mse = _runs_where(ev, "attention_loss", True), _runs_where(ev, "attention_loss", False)
    return (att, mse) if att and mse else None


def ball_earlier_with_attention(ev: Evidence, spec: dict) -> list[dict]:
    """6.2: with the attention loss the ball appears earlier (thesis 1,884k vs 2,028k). A run
    that never shows the ball counts its last sample's step (a lower bound of when it would)."""
    claim = f"{spec['id']}: the ball is reconstructed earlier with the attention loss"
    comparator = "6.2: attention 1,884k, MSE 2,028k"
    sides = _attention_sides(ev)
    if sides is None:
        return [_row(spec, claim, UNTESTABLE, "needs an attention and a plain-MSE run",
                     "not run yet", comparator=comparator)]
    firsts = [[_first_visible(ev, r, "ball") for r in runs] for runs in sides]
    if any(last is None for side in firsts for _, last in side):
        return [_row(spec, claim, UNTESTABLE, "no reconstruction samples", "no samples",
                     comparator=comparator)]
    fmt = lambda f, last: f"{f:,}" if f is not None else f"never (to {last:,})"  # noqa: E731
    text = (f"ball contrast > {VISIBLE} first at: attention "
            + ", ".join(fmt(f, la) for f, la in firsts[0]) + "; MSE "
            + ", ".join(fmt(f, la) for f, la in firsts[1]))
    n_side = min(len(s) for s in sides)
    if all(f is None for side in firsts for f, _ in side):
        return [_row(spec, claim, UNTESTABLE, text + ": the ball is in no reconstruction yet"
                     + _so_far(ev), "no ball yet" if n_side > 1 else "one run a side, no ball yet",
                     T_WELCH, n_side, comparator)]
    step = [np.asarray([f if f is not None else la for f, la in side], float) for side in firsts]
    d, lo, hi, n = M.difference_with_ci({"Breakout": step[1]}, {"Breakout": step[0]},
                                        ev.confidence)
    row = _by_interval(spec, claim, d / 1000, lo / 1000, hi / 1000, n,
                       text + f"; MSE - attention = {d / 1000:+,.0f}k steps",
                       [({"Breakout": step[1]}, {"Breakout": step[0]})],
                       comparator=comparator, confidence=ev.confidence)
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


def sharper_with_attention(ev: Evidence, spec: dict) -> list[dict]:
    """6.2: the attention loss gives sharper reconstructions (Fig. 6.2, at ~205k and ~2M
    steps). Decided on each run's objects' contrast over the whole run: the mean of paddle
    and ball contrast averaged over its samples up to the last step every run has,
    attention minus MSE over seeds; the evidence adds the samples nearest Fig. 6.2's steps."""
    claim = (f"{spec['id']}: sharper reconstructions with the attention loss (objects' "
             "contrast over the run)")
    comparator = "Fig. 6.2 (reconstructions at ~205k and ~2M, no numbers)"
    sides = _attention_sides(ev)
    if sides is None:
        return [_row(spec, claim, UNTESTABLE, "needs an attention and a plain-MSE run",
                     "not run yet", comparator=comparator)]
    runs = [r for side in sides for r in side]
    if ev.objects is None or any(r not in ev.objects.index.get_level_values("run") for r in runs):
        return [_row(spec, claim, UNTESTABLE, "no reconstruction samples", "no samples",
                     comparator=comparator)]
    upto = min(int(ev.objects.loc[r].index.max()) for r in runs)
    if upto < 150_000:
        return [_row(spec, claim, UNTESTABLE, f"samples end at {upto:,}, before ~205k",
                     "too short", comparator=comparator)]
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
    c = [{"Breakout": np.asarray([o["mean"] for o in side])} for side in over]
    d, lo, hi, n = M.difference_with_ci(c[0], c[1], ev.confidence)
    row = _by_interval(spec, claim, d, lo, hi, n, text + f"; over the run attention - MSE = "
                       f"{d:+.2f}", [(c[0], c[1])], comparator=comparator,
                       confidence=ev.confidence)
    row["evidence"] += _so_far(ev)
    return [row]


# Each check: the settings its register entry must give and those it may, beside CLAIM_KEYS
# (a name here without its function fails at import)
CHECKS = {
    "raises_average": (("comparator", "bonuses"), ()),
    "leads_on_auc": (("comparator", "leaders", "rivals"), ()),
    "mixed_per_game": (("bonuses",), ()),
    "best_final": (("leader",), ()),
    "converges_prematurely": (("bonuses",), ("at_least",)),
    "beats_random": ((), ()),
    "paddle_by": ((), ("step",)),
    "cd_best": ((), ()),
    "ball_earlier_with_attention": ((), ()),
    "sharper_with_attention": ((), ()),
}
COMPARATOR_ROWS = tuple(ROW_NAMES)
CLAIM_KEYS = ("id", "check", "source", "quote", "quantity")
FUNCTIONS = {name: globals()[name] for name in CHECKS}


def check(register: list[dict], ev: Evidence) -> pd.DataFrame:
    """The registered claims, in order: one row per checked statement."""
    rows = [row for spec in register for row in FUNCTIONS[spec["check"]](ev, spec)]
    return pd.DataFrame(rows, columns=COLUMNS)


def verdict_counts(table: pd.DataFrame) -> str:
    """'2 supported, 1 not testable (one run a side)': each verdict, qualified ones apart,
    in VERDICTS order (then by qualifier)."""
    def order(v: str):
        return (next((i for i, b in enumerate(VERDICTS) if v.startswith(b)), len(VERDICTS)), v)

    counts = table["verdict"].value_counts()
    return ", ".join(f"{counts[v]} {v}" for v in sorted(counts.index, key=order))


def sign_test(wins: int, n: int) -> float:
    """One-sided sign test over seeds: P(at least `wins` of n under a fair coin)."""
    return float(stats.binomtest(wins, n, 0.5, alternative="greater").pvalue)
