"""Progress of a command's stages, on stderr.

On a terminal a `tqdm <https://tqdm.github.io>`_ bar counts the stages and
names the one running; when stderr is not a terminal (a log file, a pipe, a
test) each stage prints one plain line as it starts; ``--quiet`` prints
nothing. Either way each stage's wall time is recorded, for the summary and
the provenance of ``result.json``.
"""

from __future__ import annotations

import contextlib
import sys
import time


class Stages:
    """The stages of one command run.

    Args:
        command: the command's name, starting each plain line (``"identify"``).
        total: how many stages are expected (the bar's length; a guess is fine).
        quiet: print nothing.
        stream: where to print (default ``sys.stderr``, looked up at each call).

    Attributes:
        times: stage name -> wall time [s], in the order run.
    """

    def __init__(self, command: str, total: int, *, quiet: bool = False, stream=None):
        self.command = command
        self.total = max(int(total), 1)
        self.quiet = quiet
        self._stream = stream
        self.times: dict[str, float] = {}
        self._count = 0
        self._bar = None
        self._start = time.perf_counter()

    @property
    def stream(self):
        """Where the progress goes: the stream given, else ``sys.stderr`` as it is now."""
        return self._stream if self._stream is not None else sys.stderr

    def _interactive(self) -> bool:
        isatty = getattr(self.stream, "isatty", None)
        return bool(isatty and isatty())

    @contextlib.contextmanager
    def stage(self, name: str):
        """Run one stage: announce it, time it.

        Args:
            name: what the stage does, in a few words (``"fitting (least squares)"``).
        """
        self._count += 1
        if not self.quiet:
            if self._interactive():
                if self._bar is None:
                    from tqdm.auto import tqdm

                    self._bar = tqdm(total=self.total, file=self.stream, leave=False, unit="stage",
                                     bar_format="{desc} {n_fmt}/{total_fmt} stages [{elapsed}]")
                self._bar.set_description_str(f"mecjax {self.command}: {name}")
            else:
                print(f"mecjax {self.command}: [{self._count}/{max(self.total, self._count)}] {name} ...",
                      file=self.stream, flush=True)
        start = time.perf_counter()
        try:
            yield
        finally:
            key = name
            k = 2
            while key in self.times:
                key = f"{name} ({k})"
                k += 1
            self.times[key] = time.perf_counter() - start
            if self._bar is not None:
                self._bar.update(1)

    def note(self, message: str) -> None:
        """Print a line (a warning, a finding) without breaking the bar; nothing is suppressed by ``quiet``."""
        if self._bar is not None:
            self._bar.write(message, file=self.stream)
        else:
            print(message, file=self.stream, flush=True)

    def elapsed(self) -> float:
        """Wall time since the stages were created [s]."""
        return time.perf_counter() - self._start

    def close(self) -> None:
        """Remove the bar (the terminal line is cleared)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Stages":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False
