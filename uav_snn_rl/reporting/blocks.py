"""Block-wise training metrics in the layout of the paper's Table 2, and the overall figures of section 4.2."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

# Episode blocks of section 4.1: four of 500 episodes, then one convergence block of 1000.
BLOCKS: tuple[tuple[int, int], ...] = ((1, 500), (501, 1000), (1001, 1500), (1501, 2000), (2001, 3000))

# Table 2 of the paper: the claimed (low, high) range of each metric, one pair per block of BLOCKS.
PAPER_TABLE2: dict[str, tuple[tuple[float, float], ...]] = {
    "success_pct": ((45, 55), (60, 70), (70, 80), (80, 88), (90, 95)),
    "mean_reward": ((180, 260), (300, 380), (380, 440), (440, 480), (480, 490)),
    "mean_windows": ((1.6, 2.0), (2.1, 2.5), (2.5, 2.8), (2.8, 2.9), (2.9, 3.0)),
    "mean_steps": ((45, 50), (43, 47), (41, 45), (39, 43), (38, 42)),
}

# Section 4.2 of the paper: the overall figures over all 3000 training episodes.
PAPER_SUMMARY: dict[str, float] = {
    "episodes": 3000,
    "successes": 1913,
    "success_rate": 0.6377,
    "mean_reward": 304.83,
    "mean_steps": 41.96,
    "mean_windows_passed": 2.10,
}

# Table 2's rows: block_table key, row label, decimals for our values, decimals the paper's ranges use.
METRICS: tuple[tuple[str, str, int, int], ...] = (
    ("success_pct", "Success rate (%)", 1, 0),
    ("mean_reward", "Avg. reward", 1, 0),
    ("mean_windows", "Avg. windows passed", 2, 1),
    ("mean_steps", "Avg. episode length (steps)", 1, 0),
)

OUTSIDE_MARK = "†"
MISSING = "–"  # a table cell without a value


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values)


def block_table(rows: Sequence[Mapping], blocks: Sequence[tuple[int, int]] = BLOCKS) -> list[dict]:
    """Per block (inclusive episode range): n episodes present and their means; None where a block is empty."""
    table = []
    for first, last in blocks:
        sel = [r for r in rows if first <= int(r["episode"]) <= last]
        entry = {"first": first, "last": last, "n": len(sel)}
        if sel:
            entry.update(
                success_pct=100.0 * _mean([int(r["success"]) for r in sel]),
                mean_reward=_mean([float(r["reward"]) for r in sel]),
                mean_windows=_mean([int(r["windows_passed"]) for r in sel]),
                mean_steps=_mean([int(r["steps"]) for r in sel]),
            )
        else:
            entry.update(success_pct=None, mean_reward=None, mean_windows=None, mean_steps=None)
        table.append(entry)
    return table


def summary(rows: Sequence[Mapping]) -> dict:
    """The overall figures of section 4.2; success_rate is a fraction, means are None without episodes."""
    n = len(rows)
    successes = sum(int(r["success"]) for r in rows)
    if n == 0:
        return {
            "episodes": 0,
            "successes": 0,
            "success_rate": None,
            "mean_reward": None,
            "mean_steps": None,
            "mean_windows_passed": None,
        }
    return {
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n,
        "mean_reward": _mean([float(r["reward"]) for r in rows]),
        "mean_steps": _mean([int(r["steps"]) for r in rows]),
        "mean_windows_passed": _mean([int(r["windows_passed"]) for r in rows]),
    }


def block_label(first: int, last: int) -> str:
    return f"{first}–{last}"


def outside_paper_range(value: float, low: float, high: float, digits: int) -> bool:
    """Whether a value, at the precision it is shown with, lies outside a claimed range."""
    return not low <= round(value, digits) <= high


def format_block_markdown(
    tables: Mapping[str, Sequence[Mapping]], paper: Mapping[str, Sequence[tuple[float, float]]] | None = PAPER_TABLE2
) -> str:
    """Table 2's layout (metrics as rows, blocks as columns) with one sub-row per source and the paper's claim.

    ``tables`` maps a source name ("this run", "reference log") to a block_table() result over the same
    blocks. A value outside the paper's claimed range is marked with a dagger.
    """
    first_table = next(iter(tables.values()))
    blocks = [(b["first"], b["last"]) for b in first_table]
    for name, table in tables.items():
        if [(b["first"], b["last"]) for b in table] != blocks:
            raise ValueError(f"block table {name!r} does not use the same blocks as the others")
    if paper is not None and blocks != list(BLOCKS):
        raise ValueError("the paper's ranges are given for BLOCKS only; pass paper=None for other blocks")

    lines = [
        "| Metric | Source | " + " | ".join(block_label(f, la) for f, la in blocks) + " |",
        "|---|---|" + "---:|" * len(blocks),
    ]
    for name, table in tables.items():
        cells = [f"{b['n']}/{b['last'] - b['first'] + 1}" for b in table]
        lines.append(f"| Episodes present | {name} | " + " | ".join(cells) + " |")
    for key, label, digits, paper_digits in METRICS:
        for name, table in tables.items():
            cells = []
            for i, b in enumerate(table):
                value = b[key]
                if value is None:
                    cells.append(MISSING)
                    continue
                text = f"{value:.{digits}f}"
                if paper is not None and outside_paper_range(value, *paper[key][i], digits):
                    text += f" {OUTSIDE_MARK}"
                cells.append(text)
            lines.append(f"| {label} | {name} | " + " | ".join(cells) + " |")
        if paper is not None:
            cells = [f"{lo:.{paper_digits}f}–{hi:.{paper_digits}f}" for lo, hi in paper[key]]
            lines.append(f"| {label} | paper (Table 2) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
