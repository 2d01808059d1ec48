"""`mbpaac study list | show | run` and `mbpaac report`: thin wrappers over the study layer."""
from __future__ import annotations

import sys
from pathlib import Path

from mbpaac.study.spec import StudyError, expand, list_studies, load_study

# Agent steps per second on the 2-core dev CPU, for `study show` estimates: PAAC and DU
# measured (results/foundation/cpu), the other bonuses scaled from DU by their extra work.
CPU_SPS = {"none": 1150, "al": 240, "dl": 270, "du": 260, "bdu": 230}


def estimate_seconds(experiment: str, cfg: dict) -> float:
    if experiment == "regression":
        return 2e-3 * cfg["steps"] * (1 + 0.2 * cfg["heads"]) + 2
    return 10 + cfg["total_steps"] / CPU_SPS.get(cfg["bonus"], 400)  # + start-up and eval


def _fmt(seconds: float) -> str:
    h, rem = divmod(int(seconds), 3600)
    return f"{h}h{rem // 60:02d}m" if h else f"{rem // 60}m{rem % 60:02d}s"


def cmd_list(args) -> int:
    for name in list_studies():
        st = load_study(name)
        print(f"{name:20s} {st.data.get('thesis_section', ''):28s} scales: {', '.join(st.scales)}")
    return 0


def cmd_show(args) -> int:
    st = load_study(args.study)
    runs = expand(st, args.scale)
    print(f"{st.title}  [{st.data.get('thesis_section', '')}]  scale={args.scale}")
    total = 0.0
    for r in runs:
        est = estimate_seconds(st.experiment, r.config)
        total += est
        steps = r.config.get("total_steps", r.config.get("steps"))
        print(f"  {r.dirname:48s} steps={steps:>12,}  ~{_fmt(est)}")
    print(f"{len(runs)} runs; estimated {_fmt(total)} of one 2-core CPU in total")
    return 0


def cmd_run(args) -> int:
    from mbpaac.study.launch import launch_local

    st = load_study(args.study)
    runs = expand(st, args.scale)
    results = Path(args.results)
    print(f"results: {results.resolve() / st.name / args.scale}", file=sys.stderr)
    try:
        if args.launcher == "ray":
            from mbpaac.study.ray_launcher import launch_ray

            statuses = launch_ray(st.experiment, runs, results)
        else:
            statuses = launch_local(st.experiment, runs, results, workers=args.workers)
    except KeyboardInterrupt:
        print("interrupted: runs in flight checkpointed (INTERRUPTED), queued runs not "
              "started; rerun the same command to resume", file=sys.stderr)
        return 130
    failed = {n: s for n, s in statuses.items() if not s.startswith("COMPLETED")}
    for n, s in failed.items():
        print(f"run {n}: {s}", file=sys.stderr)
    print(f"{len(runs) - len(failed)}/{len(runs)} runs COMPLETED under {results / st.name / args.scale}")
    if not args.no_report:
        from mbpaac.report import build_report

        out = build_report(st, args.scale, results, Path(args.reports))
        print(f"report: {out}")
    return 1 if failed else 0


def cmd_report(args) -> int:
    from mbpaac.report import build_report

    st = load_study(args.study)
    out = build_report(st, args.scale, Path(args.results), Path(args.reports))
    print(f"report: {out}")
    return 0


def _guard(func):
    def wrapped(args):
        try:
            return func(args)
        except StudyError as e:
            print(f"mbpaac: error: {e}", file=sys.stderr)
            return 2
    return wrapped


def add_study_parser(sub) -> None:
    p = sub.add_parser("study", help="list, show or run a thesis study")
    ssub = p.add_subparsers(dest="study_command", required=True)
    q = ssub.add_parser("list", help="the studies under studies/")
    q.set_defaults(func=_guard(cmd_list))
    for name, func, hlp in (("show", cmd_show, "the expanded runs and their estimated cost"),
                            ("run", cmd_run, "run the study (skips COMPLETED runs), then its report")):
        q = ssub.add_parser(name, help=hlp)
        q.add_argument("study", help="a study name under studies/ or a path to a .toml file")
        q.add_argument("--scale", default="smoke")
        q.add_argument("--results", default="results")
        q.add_argument("--reports", default="reports")
        if name == "run":
            q.add_argument("--launcher", choices=("local", "ray"), default="local")
            q.add_argument("--workers", type=int, default=None, help="local processes (default: cores)")
            q.add_argument("--no-report", action="store_true")
        q.set_defaults(func=_guard(func))
    p = sub.add_parser("report", help="build a study's report from results/")
    p.add_argument("study")
    p.add_argument("--scale", default="smoke")
    p.add_argument("--results", default="results")
    p.add_argument("--reports", default="reports")
    p.set_defaults(func=_guard(cmd_report))
