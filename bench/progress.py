"""A progress bar for long runs: rich's when rich is installed, else a small
one of our own on stderr (a plain line per step when stderr is not a terminal)."""
from __future__ import annotations

import sys
import time


class _Plain:
    def __init__(self, total: int, label: str):
        self.total, self.label, self.done = max(int(total), 1), label, 0
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.text = ""

    def advance(self, text: str = "", steps: int = 1) -> None:
        self.done = min(self.done + steps, self.total)
        self.text = text
        frac = self.done / self.total
        elapsed = time.perf_counter() - self.start
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        bar = "#" * int(frac * 30)
        line = f"{self.label:<12} [{bar:<30}] {self.done}/{self.total} {elapsed:5.0f}s eta {eta:4.0f}s {text[:40]}"
        if self.tty:
            sys.stderr.write("\r" + line.ljust(110))
            sys.stderr.flush()
        else:
            sys.stderr.write(line + "\n")

    def close(self) -> None:
        if self.tty:
            sys.stderr.write("\n")
        sys.stderr.flush()


class _Rich:
    def __init__(self, total: int, label: str):
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)
        self.progress = Progress(TextColumn(f"{label:<12}"), BarColumn(), MofNCompleteColumn(),
                                 TimeElapsedColumn(), TimeRemainingColumn(),
                                 TextColumn("{task.description}"), transient=False)
        self.progress.start()
        self.task = self.progress.add_task("", total=max(int(total), 1))

    def advance(self, text: str = "", steps: int = 1) -> None:
        self.progress.update(self.task, advance=steps, description=text[:40])

    def close(self) -> None:
        self.progress.stop()


def bar(total: int, label: str):
    """A progress bar with .advance(text) and .close()."""
    if sys.stderr.isatty():
        try:
            return _Rich(total, label)
        except Exception:        # rich missing or unusable: our own bar
            pass
    return _Plain(total, label)
