"""Readers of annotation files for the `labels` detector: one module per format, each giving every
image's labels in its file's own coordinates (`model.ImageLabels`)."""
