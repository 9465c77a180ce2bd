"""What a long training run shows while it works: a progress bar, or (without one, e.g. in sweeps whose
parallel jobs share a terminal) one line per tenth of the budget. Both carry the current success rate."""

from __future__ import annotations

import sys


class TrainProgress:
    def __init__(self, bar: bool, total: int, initial: int, unit: str, label: str = "train"):
        self.total, self.done, self.unit, self.label = int(total), int(initial), unit, label
        self._next_tenth = self._tenth() + 1
        self._bar = None
        if bar:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=label, unit=unit, dynamic_ncols=True)
        else:  # a line from the first second, then one per tenth
            self._line()

    def _line(self, rate: str = "") -> None:
        sys.stderr.write(f"[{self.label}] {min(self.done, self.total)}/{self.total} {self.unit}s{rate}\n")
        sys.stderr.flush()

    def _tenth(self) -> int:
        return 10 * self.done // max(self.total, 1)

    def update(
        self, n: int, success: float | None = None, reward: float | None = None, window: float | None = None
    ) -> None:
        """``n`` more units done; the success rate of the last 100 episodes, the last reward and opening."""
        self.done += int(n)
        if self._bar is not None:
            self._bar.update(n)
            if success is not None:
                self._bar.set_postfix(success=f"{success:.0%}", reward=f"{reward:.0f}", w=f"{window:.1f}")
        elif self._tenth() >= self._next_tenth:
            self._next_tenth = self._tenth() + 1
            self._line("" if success is None else f"  success (last 100 episodes) {success:.0%}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
