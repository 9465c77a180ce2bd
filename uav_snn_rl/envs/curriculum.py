"""Window-size curriculum: w = h = end + (start - end) * max(0, 1 - ep / warmup) (paper section 3.5)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from uav_snn_rl.envs.dynamics import FINAL_WINDOW_SIZE


@dataclass(frozen=True)
class WindowCurriculum:
    start: float = 60.0  # opening size of episode 0
    end: float = FINAL_WINDOW_SIZE  # final opening size (the task proper)
    warmup: int = 800  # episodes over which the size shrinks linearly from start to end
    enabled: bool = True  # False: every episode uses `end`

    def __post_init__(self) -> None:
        if not (self.start > 0 and self.end > 0):
            raise ValueError(f"curriculum sizes must be > 0, got start={self.start!r}, end={self.end!r}")
        if self.warmup < 0:
            raise ValueError(f"curriculum.warmup must be >= 0, got {self.warmup!r}")

    def size(self, episode):
        """Opening size for a 0-based episode index (an int, or a tensor of indices)."""
        if not self.enabled or self.warmup == 0:
            if isinstance(episode, torch.Tensor):
                return torch.full(episode.shape, float(self.end), dtype=torch.float32, device=episode.device)
            return float(self.end)
        if isinstance(episode, torch.Tensor):
            frac = (1.0 - episode.to(torch.float32) / self.warmup).clamp(min=0.0)
            return self.end + (self.start - self.end) * frac
        return self.end + (self.start - self.end) * max(0.0, 1.0 - episode / self.warmup)
