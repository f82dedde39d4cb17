"""What every ONNX plugin (detectors, monocular depth) needs from onnxruntime: providers, input sizes,
and errors that name the profile option at fault (`where`, e.g. "detector.options")."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fieldsize.errors import ConfigError, ModelOutputError


def available_providers() -> list[str]:
    import onnxruntime as ort

    return list(ort.get_available_providers())


def execution_providers(choice: str, where: str) -> list[str]:
    """'auto': CUDA when onnxruntime-gpu offers it, else CPU; 'cuda' without CUDA is an error; 'cpu'."""
    cuda = "CUDAExecutionProvider" in available_providers()
    if choice == "cuda" and not cuda:
        raise ConfigError(
            f"{where}.providers: CUDA was asked for but onnxruntime offers no CUDA (install onnxruntime-gpu)"
        )
    return (["CUDAExecutionProvider"] if cuda and choice != "cpu" else []) + ["CPUExecutionProvider"]


def first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def model_input_size(shape: list[Any], requested: tuple[int, int] | None, where: str) -> tuple[int, int]:
    """(height, width) of an image input [1, 3, H, W]: the model's own when fixed, else `input_size`."""
    if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
        raise ConfigError(f"{where}.model: expected an input of shape [1, 3, height, width], got {shape}")
    fixed = [d if isinstance(d, int) else None for d in shape[2:]]
    if None not in fixed:
        if requested is not None and tuple(fixed) != tuple(requested):
            raise ConfigError(
                f"{where}.input_size: the model's input is fixed at {fixed}, input_size {list(requested)} "
                "cannot be used"
            )
        return fixed[0], fixed[1]  # type: ignore[return-value]
    if requested is None:
        raise ConfigError(f"{where}.input_size: the model's input size is dynamic ({shape}); set input_size")
    return requested


def check_finite(output: np.ndarray, model: str | Path, where: str, what: str = "output") -> None:
    """ModelOutputError naming the model when `output` holds NaN or infinite values: thresholds compare
    False with NaN, so such a model would find nothing and say nothing (a broken export, or float16 overflow)."""
    values = np.asarray(output)
    if not np.issubdtype(values.dtype, np.floating):
        return
    finite = np.isfinite(values)
    if finite.all():
        return
    nan = int(np.isnan(values).sum())
    inf = values.size - int(finite.sum()) - nan
    raise ModelOutputError(
        f"{where}.model: {model} gave {nan} NaN and {inf} infinite values in its {what} (of {values.size}): "
        "the model is broken (a bad export, or an overflow at its precision); no detection from it can be trusted"
    )
