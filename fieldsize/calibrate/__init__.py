"""Calibration checks (`fieldsize calibrate ...`): one module per check, sharing report.py."""
