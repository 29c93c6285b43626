"""A minimal progress bar on stderr that switches itself off when stderr is not a terminal.

Library code reports progress through a callable ``progress(done, total)``; the CLI passes a
:class:`ProgressBar`, tests and API users pass nothing (``None`` means silent).
"""

from __future__ import annotations

import sys
import time


class ProgressBar:
    """Text progress bar: ``label [#####.....] 12/40  3.1 s``.

    Parameters
    ----------
    label
        Shown before the bar.
    total
        Number of steps.
    enabled
        ``None`` (default) enables the bar only if stderr is a TTY.
    logger
        Where the bar is off (a log file, a batch job), a :class:`logging.Logger` that gets one
        line per completed step with the elapsed time and an estimate of the time left, so that
        a long run shows it is alive; ``None``: silent.
    """

    def __init__(self, label: str, total: int, enabled: bool | None = None, stream=None, logger=None):
        self.stream = stream or sys.stderr
        self.enabled = (self.stream.isatty() if hasattr(self.stream, "isatty") else False) \
            if enabled is None else enabled
        self.label = label
        self.total = max(int(total), 1)
        self.done = 0
        self.t0 = time.perf_counter()
        self._last = 0.0
        self.logger = logger
        self._logged = 0

    def __call__(self, done: int, total: int | None = None) -> None:
        """Set progress to ``done`` of ``total`` steps and redraw (at most 10 times a second)."""
        if total is not None:
            self.total = max(int(total), 1)
        self.done = done
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.1 or done >= self.total):
            self._last = now
            width = 30
            k = int(width * min(done, self.total) / self.total)
            self.stream.write(f"\r{self.label} [{'#' * k}{'.' * (width - k)}] "
                              f"{done}/{self.total}  {now - self.t0:.1f} s")
            if done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
        elif not self.enabled and self.logger is not None and done > self._logged:
            self._logged = done
            elapsed = now - self.t0
            left = elapsed * (self.total - done) / done
            self.logger.info("%s: %d/%d done, %.1f min elapsed, about %.1f min left", self.label, done,
                             self.total, elapsed / 60.0, left / 60.0)

    def update(self, n: int = 1) -> None:
        """Advance by ``n`` steps."""
        self(self.done + n)

    def close(self) -> None:
        """Finish the line if the bar was drawn and not completed."""
        if self.enabled and self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
