"""Atari study reports (filled in by the report issue)."""
from __future__ import annotations


def build(study, scale, runs, problems, out):
    from mbpaac.report.common import header

    path = out / "README.md"
    path.write_text(header(study, scale, runs, problems, "see runs") + "\n")
    return path
