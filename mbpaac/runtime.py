"""How one run executes, not what it computes: what a launcher or the command line hands the
training loop, explicitly (no environment variables, no module-level hook lists). Nothing
here enters a run's config or its key."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable


@dataclass(frozen=True)
class Runtime:
    # the tqdm bar: None = on a terminal only (tqdm's own test), False = never
    progress: bool | None = None
    # torch threads of a run whose config has no thread key (the Appendix C regression)
    threads: int = 1
    # an unreadable newest checkpoint: fall back to checkpoint.prev.pt (or restart from step
    # 0) with a warning, instead of stopping with one line that says what to delete
    redo_corrupt: bool = False
    # called with the run directory after every checkpoint (the Ray launcher ships it home)
    on_checkpoint: tuple[Callable[[Path], None], ...] = ()
