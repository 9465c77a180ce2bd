"""What a long training run shows while it works: a progress bar, or (without one, e.g. in sweeps whose
parallel jobs share a terminal) one line per tenth of the budget. Both carry the current success rate."""

from __future__ import annotations

import sys


class TrainProgress:
    """``bar``: a tqdm bar (on a terminal); else a line now and one per tenth of ``total``. ``success_of`` says
    what the success rate is measured over."""

    def __init__(
        self, bar: bool, total: int, initial: int, unit: str, label: str = "train", success_of="last 100 episodes"
    ):
        self.total, self.done, self.unit, self.label = int(total), int(initial), unit, label
        self.success_of = success_of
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
                post = {"success": f"{success:.0%}"}
                if reward is not None:
                    post["reward"] = f"{reward:.0f}"
                if window is not None:
                    post["w"] = f"{window:.1f}"
                self._bar.set_postfix(post)
        elif self._tenth() >= self._next_tenth:
            self._next_tenth = self._tenth() + 1
            self._line("" if success is None else f"  success ({self.success_of}) {success:.0%}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
