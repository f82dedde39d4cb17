"""What every ONNX plugin (detectors, monocular depth) needs from onnxruntime: providers, input sizes,
and errors that name the profile option at fault (`where`, e.g. "detector.options")."""

from __future__ import annotations

from typing import Any

from fieldsize.errors import ConfigError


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
