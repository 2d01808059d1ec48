"""The budget that would decide each claim (Colas, Sigaud & Oudeyer 2018, "How Many Random
Seeds?"): for every claim over seeds, the runs a side that give `power` (0.8) at `alpha`
(0.05) for the thesis's own effect, from the spread these runs show, by the noncentral t on
Welch's (over games, Satterthwaite's) degrees of freedom (metrics.welch_power); the range of
that n that the spread's own uncertainty gives (metrics.sd_factors: a standard deviation from
3 runs is uncertain by 0.66-3.08x at 80%); and the runs to add, per variant and game.

Effects are the thesis's, in the claim's own units:
- an AUC ratio claim: the gain of the Table 6.1 row the claim is held to (ratio - 1), with the
  delta method's terms (each mean's coefficient of variation times its ratio); "leads": the
  leader's ratio in that row minus the rival's (the thesis gives no per-game ratio, so no
  per-game claim is planned);
- a final-score claim: the thesis's Table 6.2 gap as a share of its PAAC's gain over random,
  times this study's PAAC gain over random (a 2% lead at 80M is a 2% lead here).
`effect` overrides it as that share (0.11 = an 11% gain). A side with one run on a game lends
no spread: it borrows the spread of the best-measured side of the comparison on that game.
Hours are not here (a report must not depend on the machine that builds it): `mbpaac study
plan` adds them at this machine's rates. Pure functions of the claims' Evidence, no I/O.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from mbpaac.config import RANDOM_SCORES
from mbpaac.report import claims as C
from mbpaac.report import metrics as M
from mbpaac.report.common import variant_with

COLUMNS = ["claim", "effect", "effect_from", "runs_now", "seeds_a_side", "seeds_range", "add",
           "note"]


def _sd(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if len(x) >= 2 else float("nan")


def _spreads(sides: list[dict[str, np.ndarray]], games: list[str]) -> tuple[list, int, str]:
    """Per side, per game: the spread, borrowed from the best-measured side where a side has
    one run; the fewest runs any measured spread rests on; a note of what was borrowed."""
    out, fewest, borrowed = [[] for _ in sides], math.inf, set()
    for g in games:
        have = [len(s.get(g, [])) for s in sides]
        best = int(np.argmax(have))
        for i, s in enumerate(sides):
            x = s.get(g, np.array([]))
            if len(x) >= 2:
                out[i].append(_sd(x))
                fewest = min(fewest, len(x))
            else:
                out[i].append(_sd(sides[best].get(g, np.array([]))))
                borrowed.add(g)
    note = (f"spread borrowed from the best-measured side on {', '.join(sorted(borrowed))}"
            if borrowed else "")
    return out, (fewest if fewest < math.inf else 0), note


def _need(delta: float, sds: list, fewest: int, power: float, alpha: float,
          games: int | None = None) -> tuple[float, str]:
    """(n a side, 'lo..hi' from the spread's uncertainty)."""
    if any(not np.isfinite(s) for side in sds for s in side):
        return float("nan"), "-"
    one = len(sds) == 1
    n = M.seeds_for_power(delta, sds[0], None if one else sds[1], power, alpha, games=games)
    lo_f, hi_f = M.sd_factors(fewest)
    scaled = [M.seeds_for_power(delta, [s * f for s in sds[0]],
                                None if one else [s * f for s in sds[1]], power, alpha,
                                games=games)
              for f in (lo_f, hi_f)]
    return n, f"{_n(scaled[0])}..{_n(scaled[1])}"


def _n(n: float) -> str:
    return "inf" if not np.isfinite(n) else f"{int(n)}"


def _add(n: float, counts: dict[tuple[str, str], int]) -> dict[tuple[str, str], int]:
    """(variant, game) -> runs to add to reach n runs of each."""
    if not np.isfinite(n):
        return {}
    return {k: int(n) - c for k, c in counts.items() if int(n) > c}


def _row(claim, effect, source, runs_now, n, rng, add, note="") -> dict:
    return {"claim": claim, "effect": effect, "effect_from": source, "runs_now": runs_now,
            "seeds_a_side": n, "seeds_range": rng, "add": add, "note": note}


def _ratio_runs(ev: C.Evidence, variants, games) -> dict[tuple[str, str], int]:
    """The runs each variant of an AUC comparison (PAAC among them) has per game."""
    counts = {}
    for v in variants:
        for g in games:
            counts[(v, g)] = int(((ev.done["variant"] == v) & (ev.done["game"] == g)).sum())
    return counts


def _cvs(sides: list[dict[str, np.ndarray]], games: list[str]) -> tuple[list, int, str]:
    """Per side, per game: the runs' coefficient of variation (sd / mean: what a ratio of means
    inherits), borrowed from the best-measured side where a side has one run; the fewest runs
    a measured one rests on; a note of what was borrowed."""
    sds, fewest, note = _spreads(sides, games)
    means = [[float(np.mean(s[g])) if len(s.get(g, [])) else np.nan for g in games]
             for s in sides]
    out = []
    for i, side in enumerate(sds):
        row = []
        for j, (sd, g) in enumerate(zip(side, games)):
            own = len(sides[i].get(g, [])) >= 2
            if own:
                row.append(sd / means[i][j])
            else:  # the borrowed spread is the best side's CV
                best = int(np.argmax([len(s.get(g, [])) for s in sides]))
                row.append(sds[best][j] / means[best][j])
        out.append(row)
    return out, fewest, note


def _raises_average(ev, spec, effect, power, alpha) -> list[dict]:
    """The runs a side whose delta-method test of the row's average ratio has `power` for the
    thesis's gain (that row's ratio - 1), from the runs' coefficients of variation."""
    rows, row = [], spec["comparator"]
    paac = C._label(ev, "none")
    for bonus in spec["bonuses"]:
        v = C._label(ev, bonus)
        if v is None or paac is None:
            continue
        claim = C.raises_claim(spec, v)
        ref = C._thesis_ratio(ev, row, bonus)
        gain = effect if effect is not None else (None if ref is None else ref - 1)
        source = "--effect" if effect is not None else f"thesis Table 6.1 '{C.ROW_NAMES[row]}'"
        why = C._row_blocker(ev, row, [v])
        if why:
            why += ("; no number of seeds tests the row at this scale"
                    if why.startswith("ratio undefined") else "")
            rows.append(_row(claim, np.nan if gain is None else gain, source, "-", np.nan, "-",
                             {}, why))
            continue
        games = C._games_of(ev, row)
        a, base = C._arrays(C._aucs(ev, v, games)), C._arrays(C._aucs(ev, paac, games))
        if gain is None:
            rows.append(_row(claim, np.nan, "none", _runs_text([a]), np.nan, "-", {},
                             "the thesis gives no ratio for this variant"))
            continue
        cvs, fewest, note = _cvs([a, base], games)
        if not fewest:
            rows.append(_row(claim, gain, source, _runs_text([a, base]), np.nan, "-", {},
                             "one run a game: no spread to plan from (a second seed "
                             "measures it)"))
            continue
        r = np.array([a[g].mean() / base[g].mean() for g in games])
        sds = [list(r * np.array(cvs[0])), list(r * np.array(cvs[1]))]
        n, rng = _need(gain, sds, fewest, power, alpha)
        rows.append(_row(claim, gain, source, _runs_text([a, base]), n, rng,
                         _add(n, _ratio_runs(ev, [v, paac], games)), note))
    return rows


def _runs_text(sides) -> str:
    counts = sorted({len(x) for s in sides for x in s.values()})
    return "..".join(str(c) for c in (counts[0], counts[-1])) if len(counts) > 1 else str(counts[0])


def _leads_on_auc(ev, spec, effect, power, alpha) -> list[dict]:
    """Every gap of a leader to a rival must be decided, so the largest n binds; each gap's
    terms are the delta method's (leader, rival and PAAC, ratio_gap_with_ci)."""
    rows, row = [], spec["comparator"]
    paac = C._label(ev, "none")
    for bonus in spec["leaders"]:
        mine = C._label(ev, bonus)
        others = [r for r in spec["rivals"] if r != bonus]
        labels = {r: C._label(ev, r) for r in others if C._label(ev, r) is not None}
        if mine is None or paac is None or not labels:
            continue
        claim = C.leads_claim(spec, mine, others)
        source = "--effect" if effect is not None else f"thesis Table 6.1 '{C.ROW_NAMES[row]}'"
        why = C._row_blocker(ev, row, [mine, *labels.values()])
        if why:
            rows.append(_row(claim, np.nan, source, "-", np.nan, "-", {}, why))
            continue
        games = C._games_of(ev, row)
        a, base = C._arrays(C._aucs(ev, mine, games)), C._arrays(C._aucs(ev, paac, games))
        worst, worst_rng, add, notes = 0.0, "-", {}, []
        for rival, label in labels.items():
            b = C._arrays(C._aucs(ev, label, games))
            ra = np.array([a[g].mean() / base[g].mean() for g in games])
            rb = np.array([b[g].mean() / base[g].mean() for g in games])
            ref_a, ref_b = C._thesis_ratio(ev, row, bonus), C._thesis_ratio(ev, row, rival)
            gap = effect if effect is not None else (
                np.nan if ref_a is None or ref_b is None else ref_a - ref_b)
            cvs, fewest, note = _cvs([a, b, base], games)
            sds = [list(ra * np.array(cvs[0])) + list((ra - rb) * np.array(cvs[2])),
                   list(rb * np.array(cvs[1]))]
            n, rng, why = _gap_need(mine, gap, f"{gap:+.3f}", sds, fewest, note, power, alpha,
                                    len(games))
            notes.append(f"vs {label}: {why}")
            if n > worst or worst == 0:
                worst, worst_rng = n, rng
            for k, c in _add(n, _ratio_runs(ev, [mine, label, paac], games)).items():
                add[k] = max(add.get(k, 0), c)
        rows.append(_row(claim, np.nan, source, _runs_text([a, base]), worst, worst_rng,
                         add if np.isfinite(worst) else {},
                         "every gap must be decided, the largest n binds: " + "; ".join(notes)))
    return rows


def _gap_need(mine: str, gap: float, words: str, sds: list, fewest: int, note: str,
              power: float, alpha: float, games: int | None = None) -> tuple[float, str, str]:
    """(n a side, its range, the words) to decide one gap of a 'leads' claim: none without a
    spread, a thesis effect, or a thesis in which `mine` leads."""
    if not fewest:
        return math.inf, "-", "no spread to plan from"
    if not np.isfinite(gap):
        return math.inf, "-", "no thesis effect"
    if gap <= 0:
        return math.inf, "-", f"the thesis's own {mine} does not lead it ({words})"
    n, rng = _need(gap, sds, fewest, power, alpha, games=games)
    return n, rng, f"{_n(n)} ({rng}) for {words}" + (f"; {note}" if note else "")


def _lead_plan(claim: str, mine: str, values: dict[str, dict[str, np.ndarray]], gap_of,
               counts_of, source: str, power: float, alpha: float) -> dict:
    """A 'best of all' claim: every gap to a rival must be decided, so the largest n binds.
    gap_of(rival) -> (the thesis's gap in the claim's units or nan, its words)."""
    worst, worst_rng, add, notes = 0.0, "-", {}, []
    for rival, by_game in values.items():
        if rival == mine:
            continue
        gap, words = gap_of(rival)
        games = sorted(set(values[mine]) & set(by_game))
        sds, fewest, note = _spreads([values[mine], by_game], games)
        n, rng, why = _gap_need(mine, gap, words, sds, fewest, note, power, alpha)
        notes.append(f"vs {rival}: {why}")
        if n > worst or worst == 0:
            worst, worst_rng = n, rng
        for k, c in _add(n, counts_of(rival, games)).items():
            add[k] = max(add.get(k, 0), c)
    return _row(claim, np.nan, source, _runs_text(list(values.values())), worst, worst_rng,
                add if np.isfinite(worst) else {},
                "every gap must be decided, the largest n binds: " + "; ".join(notes))


def _best_final(ev, spec, effect, power, alpha) -> list[dict]:
    rows = []
    if ev.done.empty or "variant" not in ev.done:
        return rows
    du, paac = C._label(ev, spec["leader"]), variant_with(ev.done, "none")
    ref = ev.thesis.get("final_score", {})
    for game, g in ev.done.groupby("game"):
        claim = C.best_final_claim(spec, du, game)
        finals = C._finals(ev, g)
        if du not in finals or paac not in finals or len(finals) < 2:
            continue
        values = {v: {game: np.asarray(x)} for v, x in finals.items()}
        ours = float(np.mean(finals[paac])) - RANDOM_SCORES.get(game, 0.0)
        t = ref.get(game, {})
        t_gain = t.get("PAAC", np.nan) - t.get("Random", np.nan)
        leader = spec["leader"].upper()

        def gap_of(rival, t=t, t_gain=t_gain, ours=ours, leader=leader):
            share = effect if effect is not None else (
                (t.get(leader, np.nan) - t.get(rival, np.nan)) / t_gain if t_gain else np.nan)
            if not np.isfinite(share):
                return np.nan, ""
            return share * ours, f"{share * ours:+.3g} ({share:+.1%} of PAAC's gain over random)"

        def counts_of(rival, games, finals=finals, game=game):
            return {(v, game): len(finals[v]) for v in (du, rival)}

        rows.append(_lead_plan(claim, du, values, gap_of, counts_of,
                               "--effect" if effect is not None else "thesis Table 6.2",
                               power, alpha))
    return rows


PLANNERS = {"raises_average": _raises_average, "leads_on_auc": _leads_on_auc,
            "best_final": _best_final}


def plan(register: list[dict], ev: C.Evidence, effect: float | None = None,
         power: float = 0.8, alpha: float = 0.05) -> pd.DataFrame:
    """One row per registered claim that is decided over seeds and has a thesis effect to plan
    for (the others have no plan: a claim over single runs' episodes or samples, or one the
    thesis gives no size for, is not a question of seeds)."""
    rows = []
    for spec in register:
        if spec["check"] in PLANNERS:
            rows += PLANNERS[spec["check"]](ev, spec, effect, power, alpha)
    return pd.DataFrame(rows, columns=COLUMNS)


def add_text(add: dict) -> str:
    """'Seaquest: DU +1, PAAC +1; Qbert: ...' (or '-')."""
    by_game: dict[str, list[str]] = {}
    for (v, g), k in sorted(add.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        by_game.setdefault(g, []).append(f"{v} +{k}")
    return "; ".join(f"{g}: {', '.join(x)}" for g, x in by_game.items()) or "-"


def table(p: pd.DataFrame) -> pd.DataFrame:
    """The plan as power.csv shows it."""
    t = p.copy()
    t["seeds_a_side"] = [_n(n) if not np.isnan(n) else "-" for n in t["seeds_a_side"]]
    t["runs_to_add"] = [add_text(a) for a in t["add"]]
    t["effect"] = [f"{e:+.3f}" if np.isfinite(e) else "-" for e in t["effect"]]
    return t.drop(columns=["add"]).set_index("claim")
