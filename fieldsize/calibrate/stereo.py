"""Stereo figures of the RealSense D435 that the checks assume unless told otherwise. Kept apart from the
checks so the CLI can show them as option defaults without importing NumPy."""

D435_BASELINE_MM = 50.0
