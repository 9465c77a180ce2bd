"""Reports of training runs beside the reference implementation's log and the paper's Table 2."""

from uav_snn_rl.reporting.blocks import BLOCKS, PAPER_SUMMARY, PAPER_TABLE2, block_table, format_block_markdown, summary
from uav_snn_rl.reporting.reference import load_reference, parse_reference_log, parse_reference_summary
from uav_snn_rl.reporting.report import write_report
from uav_snn_rl.reporting.stats import rolling_mean, wilson_interval

__all__ = [
    "BLOCKS",
    "PAPER_SUMMARY",
    "PAPER_TABLE2",
    "block_table",
    "format_block_markdown",
    "summary",
    "load_reference",
    "parse_reference_log",
    "parse_reference_summary",
    "rolling_mean",
    "wilson_interval",
    "write_report",
]
