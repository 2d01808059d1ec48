"""How one run executes, not what it computes: what a launcher or the command line hands the
training loop, explicitly (no environment variables, no module-level hook lists). Nothing
here enters a run's config or its key."""
from __future__ import annotations

import contextlib
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable


class Interrupted(KeyboardInterrupt):
    """SIGTERM or Ctrl-C: the run checkpointed and stopped (sacred records INTERRUPTED)."""


class StopRequest:
    """SIGTERM / SIGINT set a flag; the loop checkpoints at the end of the current update and
    raises Interrupted. A second Ctrl-C interrupts at once (KeyboardInterrupt).

    A Runtime carries one: the experiment installs it before the run starts, so a signal
    during start-up (imports, env creation, a checkpoint's load) is held until the loop can
    stop cleanly, and a launcher's worker passes a stop it received to it with `request`."""

    def __init__(self):
        self.signal: int | None = None
        self.depth = 0

    def request(self, signum: int) -> None:
        self.signal = self.signal or signum

    def _handler(self, signum, frame):
        if self.signal == signal.SIGINT and signum == signal.SIGINT:
            raise KeyboardInterrupt  # Ctrl-C twice: now
        self.request(signum)

    @contextlib.contextmanager
    def installed(self):
        """Handle SIGTERM / SIGINT inside the block (nested blocks share the outer one's);
        the flag is cleared when the outermost block ends."""
        main = threading.current_thread() is threading.main_thread()
        old = ({s: signal.signal(s, self._handler) for s in (signal.SIGTERM, signal.SIGINT)}
               if main and self.depth == 0 else {})  # signals reach the main thread only
        self.depth += 1
        try:
            yield self
        finally:
            self.depth -= 1
            for s, h in old.items():
                signal.signal(s, h)
            if self.depth == 0:
                self.signal = None

    def check(self, where: str) -> None:
        """Raise Interrupted if a stop was requested (before the loop has anything to save)."""
        if self.signal is not None:
            name = signal.Signals(self.signal).name
            print(f"{name} {where}: stopped before training; rerun to resume", flush=True)
            raise Interrupted(f"{name} {where}")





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
    # the run's stop request: SIGTERM / Ctrl-C while it runs, or a launcher's `request`
    stop: StopRequest = field(default_factory=StopRequest, compare=False)
