"""A ``TrainingSink`` for terminals: a progress bar on stderr, every record kept in memory."""

from __future__ import annotations

import sys
from typing import TextIO

from tqdm import tqdm

from worker.config.sink import EpisodeRecord, EvaluationRecord, MemorySink

PROGRESS_BAR_DELAY_S = 2.0  # short runs finish before the bar would appear
PROGRESS_RESOLUTION = 1000  # bar units per run


class ConsoleSink(MemorySink):
    """Collects records like ``MemorySink`` and shows a tqdm bar (stderr) of ``progress``.

    The bar appears only when the run lasts longer than ``PROGRESS_BAR_DELAY_S``. ``log`` messages
    go to stderr above the bar, so stdout stays clean for tables and JSON.
    """

    def __init__(
        self,
        description: str = "run",
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        stop_after_episodes: int | None = None,
    ) -> None:
        super().__init__(stop_after_episodes=stop_after_episodes)
        self._stream = stream if stream is not None else sys.stderr
        self._bar = tqdm(
            total=PROGRESS_RESOLUTION,
            desc=description,
            file=self._stream,
            delay=PROGRESS_BAR_DELAY_S,
            disable=not enabled,
            unit="‰",
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}{postfix}",
            leave=False,
        )

    def episode_finished(self, record: EpisodeRecord) -> None:
        super().episode_finished(record)
        self._bar.set_postfix(
            episode=record.episode,
            A_f=f"{record.A_f:.3f}",
            E_mpc=f"{record.E_mpc:.4f}",
            refresh=False,
        )

    def evaluation_finished(self, record: EvaluationRecord) -> None:
        super().evaluation_finished(record)

    def progress(self, fraction: float) -> None:
        super().progress(fraction)
        target = round(min(max(fraction, 0.0), 1.0) * PROGRESS_RESOLUTION)
        if target > self._bar.n:
            self._bar.update(target - self._bar.n)

    def log(self, message: str) -> None:
        super().log(message)
        self._bar.write(message, file=self._stream)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> ConsoleSink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
