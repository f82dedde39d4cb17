"""Benchmarks the project ships: speed (frames/s, ms per stage) and accuracy against ground truth."""
