"""`fieldsize export`: size distributions per fruit class and size class from one or many survey runs."""

from fieldsize.export.report import Report, build_report
from fieldsize.export.runs import FruitRecord, Run, read_runs
from fieldsize.export.schemes import Scheme, SizeClass, bands_scheme, choose_scheme
from fieldsize.export.writers import write_outputs

__all__ = [
    "FruitRecord", "Report", "Run", "Scheme", "SizeClass", "bands_scheme", "build_report", "choose_scheme",
    "read_runs", "write_outputs",
]
