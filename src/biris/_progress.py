"""Progress on stderr, shared by a training run (``RunProgress``) and a sweep
(``biris.experiments.runner.SweepProgress``): the speed and ETA of a run, times as
``H:MM:SS``, and the status line: redrawn in place on a terminal, one plain line per
update anywhere else (a log file, a pipe), never a carriage return there.

Imports nothing of biris: the agents and the experiments both use it.
"""

from __future__ import annotations

import collections
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field


def hms(seconds: float, hour_digits: int = 1) -> str:
    """A time as ``H:MM:SS``, the hours not wrapped at a day.

    Args:
      seconds: the time; NaN or infinite when not known.
      hour_digits: the hours padded with zeros to this many digits.

    Returns:
      The text, ``?`` when the time is not known.
    """
    if not math.isfinite(seconds):
        return "?"
    s = int(seconds)
    return f"{s // 3600:0{hour_digits}d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def is_terminal(stream) -> bool:
    """Whether ``stream`` is a terminal (its ``isatty()``; False when it has none).

    Args:
      stream: a file-like object.

    Returns:
      True on a terminal.
    """
    isatty = getattr(stream, "isatty", None)
    return bool(isatty()) if callable(isatty) else False


def draw_line(stream, line: str, *, tty: bool, end: bool = False) -> None:
    """Write a status line: on a terminal over the line before (the line stays open
    unless ``end``), elsewhere as a line of its own.

    Args:
      stream: where to write.
      line: the text.
      tty: whether ``stream`` is a terminal.
      end: on a terminal, end the line (the next one starts below it).
    """
    if tty:
        print("\r\033[K" + line, end="\n" if end else "", file=stream, flush=True)
    else:
        print(line, file=stream, flush=True)


def steps_per_s(step: int, wall_s: float) -> float:
    """The speed of a run: environment steps of each seed per second of training.

    Warm-up, updates and evaluations are included. ``RunResult.steps_per_s``, the progress
    display and TensorBoard's ``perf/steps_per_s`` all show this figure.

    Args:
      step: the steps of each seed so far.
      wall_s: the seconds of training so far.

    Returns:
      ``step / wall_s``; 0 before any time has passed.
    """
    return step / wall_s if wall_s > 0 else 0.0


def window_rate(samples: Sequence[tuple[float, int]]) -> float:
    """Steps per second from the first to the last of ``samples``.

    Args:
      samples: ``(time, step)`` pairs, oldest first.

    Returns:
      The rate; NaN with fewer than two samples, or no time between them.
    """
    if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
        return math.nan
    (t0, step0), (t1, step1) = samples[0], samples[-1]
    return (step1 - step0) / (t1 - t0)


def phase(step: int, warmup: int) -> str:
    """The phase of a run at ``step``.

    Args:
      step: the steps of each seed so far.
      warmup: the random warm-up's steps.

    Returns:
      ``"warm-up"`` (uniform random actions, no update) before step ``warmup``, then
      ``"learning"`` (a gradient update each step, several times slower).
    """
    return "learning" if step >= warmup else "warm-up"


def eta_s(total: int, step: int, warmup: int, samples: Sequence[tuple[float, int]]) -> float:
    """Seconds left of a run at ``step``: the steps left over the rate of ``samples`` (the
    last ones of the current phase). NaN (shown as ``?``) while that rate is not yet the
    one to go by: in a warm-up that learning follows (the learning steps set the pace,
    and none has been timed), and before two samples of the phase.

    Args:
      total: the run's last step.
      step: the current step.
      warmup: the first learning step.
      samples: ``(time, step)`` pairs of the current phase, oldest first.

    Returns:
      The estimated seconds to ``total``; 0 at the end; NaN when not known yet.
    """
    if step >= total:
        return 0.0
    if phase(step, warmup) == "warm-up" and warmup < total:
        return math.nan
    rate = window_rate(samples)
    return (total - step) / rate if rate > 0 else math.nan


@dataclass
class RunProgress:
    """The progress of a run on stderr (or ``stream``): steps, the run's steps/s (the
    figure of ``steps_per_s``, which the caller gives), the ETA and the last evaluation.

    The ETA (``eta_s``) goes by the rate of the last ``window_s`` seconds of the current
    phase: the fast random warm-up and the compile of the first update do not enter it,
    and it shows ``?`` until learning steps have been timed.

    On a terminal a progress bar (rich), redrawn at most every ``every_s`` seconds; anywhere
    else (a log file, a pipe) one plain line per evaluation, never a carriage return.
    ``tty=None`` asks the stream."""

    total: int
    warmup: int = 0
    stream: object = None
    every_s: float = 1.0
    window_s: float = 30.0
    last: float = -math.inf
    last_eval: str = "-"
    history: collections.deque = field(default_factory=collections.deque)
    tty: bool | None = None
    _bar: object = None
    _phase: str | None = None

    def __post_init__(self):
        if self.tty is None:
            self.tty = is_terminal(self.out)

    @property
    def out(self):
        """The stream the progress is written to (stderr unless given)."""
        return self.stream or sys.stderr

    def _sample(self, step: int, now: float) -> None:
        current = phase(step, self.warmup)
        if current != self._phase:  # a new phase: its rate is timed from here
            self.history.clear()
            self._phase = current
        self.last = now
        self.history.append((now, step))
        while len(self.history) > 2 and now - self.history[1][0] >= self.window_s:
            self.history.popleft()

    def status(self, step: int, rate: float) -> str:
        """The status after the step count: steps/s, ETA and the last evaluation.

        Args:
          step: the current step.
          rate: the run's steps/s so far.

        Returns:
          The text.
        """
        eta = eta_s(self.total, step, self.warmup, self.history)
        return f"{rate:.0f} steps/s | ETA {hms(eta, 2)} | last eval {self.last_eval}"

    def line(self, step: int, rate: float) -> str:
        """The plain line of an evaluation.

        Args:
          step: the current step.
          rate: the run's steps/s so far.

        Returns:
          ``step <step>/<total> | <status>``.
        """
        return f"step {step}/{self.total} | {self.status(step, rate)}"

    def __call__(self, step: int, rate: float, force: bool = False) -> None:
        """At ``step``, the run's steps/s ``rate`` so far."""
        now = time.perf_counter()
        new_phase = phase(step, self.warmup) != self._phase
        if not (force or new_phase) and now - self.last < self.every_s:
            return
        self._sample(step, now)
        if self.tty:
            self._draw(step, rate)

    def evaluated(self, step: int, rate: float, value: str) -> None:
        """Record the evaluation at ``step``; off a terminal, print its line.

        Args:
          step: the step of the evaluation.
          rate: the run's steps/s so far.
          value: the evaluation as shown (the mean test return).
        """
        self.last_eval = value
        self._sample(step, time.perf_counter())
        if self.tty:
            self._draw(step, rate)
        else:
            draw_line(self.out, self.line(step, rate), tty=False)

    def _draw(self, step: int, rate: float) -> None:
        if self._bar is None:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            console = Console(file=self.out, force_terminal=True)
            self._bar = Progress(
                TextColumn("step"),
                MofNCompleteColumn(),
                BarColumn(),
                TextColumn("{task.fields[status]}"),
                console=console,
                auto_refresh=False,
            )
            self._task = self._bar.add_task("train", total=self.total, status="")
            self._bar.start()
        self._bar.update(self._task, completed=step, status=self.status(step, rate))
        self._bar.refresh()

    def close(self, step: int, rate: float) -> None:
        """The final state; on a terminal, leave the bar drawn and release the display.

        Args:
          step: the last step.
          rate: the run's steps/s.
        """
        if self.tty:
            self._sample(step, time.perf_counter())
            self._draw(step, rate)
            self._bar.stop()
            self._bar = None
