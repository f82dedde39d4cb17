"""Depth from a monocular relative-depth network (seed 001, Kong et al.), read at the box centre.

The paper runs a MiDaS-style network (ResNeXt-101, trained with MiDaS' scale- and shift-invariant loss,
with content-adaptive multi-resolution merging) and reads its relative depth v at the box centre
((u1 + u2) / 2, (v1 + v2) / 2, eq. 3). Relative depth becomes metric by eq. 5, borrowed from the Kinect's
raw-disparity relation:

    d = 8 * B * Fx / (Vmax - v)        d in metres

with B = 0.075 m the Kinect's projector-to-IR-camera baseline, Fx = 367.749 the IR camera's horizontal
focal length in pixels, v the relative depth and Vmax "the maximum relative depth", calibrated from known
distances (Table 2: 749.54 at 30 cm down to 305.11 at 150 cm; `paper_vmax` does that step). Solving eq. 5
with Table 2 gives v of about 14 at 30 cm rising to 158 at 150 cm: the paper's v grows with distance.
Eq. 5 is 1/d = (Vmax - v) / (8 B Fx), affine in v in inverse depth, so fieldsize evaluates every
calibration as one affine map of the network output r, in inverse depth (z = 1 / (s*r + t)) or in depth
(z = s*r + t), z in mm:

- `calibration: paper`: eq. 5 with the paper's constants (s = -1/(8 B Fx), t = Vmax/(8 B Fx), per metre);
- `calibration: scale_shift`: the `scale` and `shift` options, in the space `output` names;
- `fit: per_frame`: scale and shift fitted robustly, each frame, to the frame's valid depth pixels (a depth
  camera with holes); a frame with too few valid pixels falls back to the fixed calibration, or gets no
  depth when there is none (no `scale`).

The network runs once per frame whatever the number of detections; its map is resized back to the frame.
The depth stands for the fruit's front surface, like the depth-camera samplers'.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import cv2
import numpy as np
from pydantic import Field, model_validator
from typing_extensions import Self

from fieldsize.errors import ConfigError
from fieldsize.protocols import PluginConfig
from fieldsize_builtin._onnx_runtime import execution_providers, first_line, model_input_size
from fieldsize.types import DepthSamples, Detections, Flag, Frame
from fieldsize_builtin._common import box_center_pixel, center_index

WHERE = "sampler.options"
_MAD_TO_SIGMA = 1.4826  # the median absolute deviation of a normal distribution is 0.6745 sigma

Unit = Annotated[float, Field(ge=0.0, le=1.0)]
Spread = Annotated[float, Field(gt=0.0, le=10.0)]
Side = Annotated[int, Field(ge=8, le=4096)]


def paper_vmax(d_m: float, v: float, B: float = 0.075, Fx: float = 367.749) -> float:
    """Vmax that makes eq. 5 give distance `d_m` (metres) for relative depth `v`: the paper's calibration."""
    return v + 8.0 * B * Fx / d_m


def robust_scale_shift(
    r: np.ndarray, target: np.ndarray, *, cutoff: float = 3.0, iterations: int = 20
) -> tuple[float, float] | None:
    """Least squares of target = s*r + t, refitted on the inliers until they stop changing.

    Inliers are the points whose residual is within `cutoff` robust standard deviations (1.4826 x the
    median absolute deviation) of the median residual. None when r does not vary (no unique fit).
    """
    r = np.asarray(r, np.float64)
    target = np.asarray(target, np.float64)
    a = np.stack([r, np.ones_like(r)], axis=1)
    keep = np.ones(r.size, bool)
    floor = 1e-12 * float(np.max(np.abs(target), initial=0.0))  # exact data: no spread to scale by
    s = t = 0.0
    for _ in range(iterations):
        if np.count_nonzero(keep) < 2 or np.ptp(r[keep]) == 0:
            return None
        (s, t), *_ = np.linalg.lstsq(a[keep], target[keep], rcond=None)
        residual = target - (s * r + t)
        centre = np.median(residual[keep])
        spread = _MAD_TO_SIGMA * np.median(np.abs(residual[keep] - centre))
        inliers = np.abs(residual - centre) <= max(cutoff * spread, floor)
        if np.array_equal(inliers, keep):
            break
        keep = inliers
    return float(s), float(t)


@dataclass(frozen=True)
class Affine:
    """z in mm from the network output r: 1 / (s*r + t) in inverse depth, s*r + t in depth; NaN where <= 0."""

    inverse: bool
    s: float
    t: float

    def depth_mm(self, r: np.ndarray) -> np.ndarray:
        lin = self.s * r.astype(np.float64) + self.t
        with np.errstate(divide="ignore", invalid="ignore"):
            z = 1.0 / lin if self.inverse else lin
        return np.where(lin > 0, z, np.nan)


class MonocularOnnx:
    """Metric depth at the box centre from a relative-depth ONNX network and a calibration."""

    needs_depth = False  # RGB-only input is enough, unless only the per-frame fit gives depth (set per instance)

    class Config(PluginConfig):
        model: Path = Field(
            description="The relative-depth .onnx model: input [1, 3, H, W] RGB, output [1, H, W] or "
            "[1, 1, H, W]; in a profile a relative path is taken from the profile's folder, ~ and $VARIABLES "
            "are expanded."
        )
        providers: Literal["auto", "cpu", "cuda"] = Field(
            "auto", description="onnxruntime execution provider: auto = CUDA when onnxruntime-gpu offers it, else CPU."
        )
        threads: int = Field(0, ge=0, le=256, description="Intra-op threads of onnxruntime (0 = its own choice).")
        input_size: tuple[Side, Side] | None = Field(
            None,
            description="Network input [height, width] for a model with a dynamic input size; a model with a "
            "fixed size uses its own.",
        )
        keep_aspect: bool = Field(
            False,
            description="Resize keeping the frame's aspect ratio and pad the rest (with the mean colour) instead "
            "of stretching to the input size.",
        )
        mean: tuple[Unit, Unit, Unit] = Field(
            (0.485, 0.456, 0.406),
            description="Per-channel (RGB) mean subtracted after scaling to 0-1 (MiDaS: ImageNet's; DPT: 0.5).",
        )
        std: tuple[Spread, Spread, Spread] = Field(
            (0.229, 0.224, 0.225),
            description="Per-channel (RGB) standard deviation divided by after the mean (MiDaS: ImageNet's; DPT: 0.5).",
        )
        output: Literal["inverse_depth", "depth"] = Field(
            "inverse_depth",
            description="What the network predicts up to scale and shift: inverse_depth (disparity-like, larger "
            "is nearer, as MiDaS and DPT: z = 1/(scale*r + shift)) or depth (z = scale*r + shift). Not used by "
            "calibration paper, whose eq. 5 fixes the form.",
        )
        window_px: int = Field(
            0,
            ge=0,
            le=50,
            description="Median over the (2n+1)x(2n+1) pixels around the box centre (0 = the centre pixel, as "
            "the paper).",
        )
        calibration: Literal["scale_shift", "paper"] = Field(
            "scale_shift",
            description="Relative to metric depth: scale_shift (the scale and shift options) or paper (seed 001 "
            "eq. 5, d = 8*B*Fx/(Vmax - v), with the options B, Fx, Vmax).",
        )
        scale: float | None = Field(
            None,
            ge=-1e9,
            le=1e9,
            description="s in z = 1/(s*r + t) (inverse_depth, s*r + t in 1/mm) or z = s*r + t (depth, in mm); "
            "not 0. Required with calibration scale_shift unless fit is per_frame (then frames the fit cannot "
            "use get no depth).",
        )
        shift: float = Field(0.0, ge=-1e9, le=1e9, description="t in the same relation, same units as s*r.")
        B: float = Field(
            0.075, gt=0.0, le=10.0, description="Eq. 5's baseline in metres (paper: 0.075 m, the Kinect's)."
        )
        Fx: float = Field(
            367.749, gt=0.0, le=100_000.0, description="Eq. 5's focal length in pixels (paper: 367.749)."
        )
        Vmax: float | None = Field(
            None,
            ge=-1e9,
            le=1e9,
            description="Eq. 5's maximum relative depth, calibrated from a known distance (paper Table 2: 749.54 "
            "at 30 cm ... 305.11 at 150 cm); required with calibration paper.",
        )
        fit: Literal["none", "per_frame"] = Field(
            "none",
            description="per_frame: fit scale and shift to each frame's valid depth pixels (robust least squares "
            "in the calibration's space) and use the fixed calibration only where a frame has too few.",
        )
        fit_min_pixels: int = Field(
            100, ge=10, le=10_000_000, description="Fewest valid depth pixels a frame needs for the per-frame fit."
        )
        fit_max_pixels: int = Field(
            20_000,
            ge=100,
            le=10_000_000,
            description="The per-frame fit uses at most this many valid pixels, evenly spaced through the frame.",
        )

        @model_validator(mode="after")
        def _calibration_complete(self) -> Self:
            if self.calibration == "paper" and self.Vmax is None:
                raise ValueError("calibration 'paper' needs Vmax (eq. 5's maximum relative depth)")
            if self.calibration == "scale_shift" and self.scale is None and self.fit == "none":
                raise ValueError("calibration 'scale_shift' needs scale (or fit: per_frame)")
            if self.scale == 0:
                raise ValueError("scale must not be 0")
            return self

    def __init__(self, config: Config) -> None:
        self.config = config
        self.model = _DepthModel(config)
        self._inverse = config.calibration == "paper" or config.output == "inverse_depth"
        self.calibration: Affine | None = None  # the fixed one; None: only the per-frame fit gives depth
        if config.calibration == "paper":
            assert config.Vmax is not None
            per_mm = 8.0 * config.B * config.Fx * 1000.0  # eq. 5 with d in mm: 1/d = (Vmax - v) / per_mm
            self.calibration = Affine(True, -1.0 / per_mm, config.Vmax / per_mm)
        elif config.scale is not None:
            self.calibration = Affine(self._inverse, config.scale, config.shift)
        self.needs_depth = self.calibration is None  # fit: per_frame without a fixed calibration to fall back on
        self._cached: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None  # index, colour, depth, map

    def _fitted(self, frame: Frame, relative: np.ndarray) -> Affine | None:
        """The frame's own scale and shift from its valid depth, else the fixed calibration (None: no depth)."""
        rows, cols = np.nonzero(frame.depth)
        if rows.size < self.config.fit_min_pixels:
            return self.calibration
        step = -(-rows.size // self.config.fit_max_pixels)
        rows, cols = rows[::step], cols[::step]
        r = relative[rows, cols]
        finite = np.isfinite(r)
        z = frame.depth[rows, cols][finite] * frame.depth_mm_per_unit
        fit = robust_scale_shift(r[finite], 1.0 / z if self._inverse else z)
        return self.calibration if fit is None else Affine(self._inverse, *fit)

    def depth_map_mm(self, frame: Frame) -> np.ndarray:
        """The frame's metric depth (mm, NaN where the calibration gives none); the network runs once a frame."""
        cached = self._cached
        if cached and cached[0] == frame.index and cached[1] is frame.color and cached[2] is frame.depth:
            return cached[3]
        relative = self.model.relative_depth(frame.color)
        affine = self._fitted(frame, relative) if self.config.fit == "per_frame" else self.calibration
        depth = np.full(relative.shape, np.nan) if affine is None else affine.depth_mm(relative)
        self._cached = (frame.index, frame.color, frame.depth, depth)
        return depth

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples:
        n = len(detections)
        if n == 0:
            return DepthSamples.empty()
        depth = self.depth_map_mm(frame)
        pixel = box_center_pixel(detections)
        rows, cols = center_index(pixel, frame.shape)
        r = self.config.window_px
        depth_mm = np.full(n, np.nan)
        fill = np.zeros(n)
        for i in range(n):
            window = depth[max(rows[i] - r, 0) : rows[i] + r + 1, max(cols[i] - r, 0) : cols[i] + r + 1]
            finite = window[np.isfinite(window)]
            if finite.size:
                depth_mm[i] = float(np.median(finite))
            fill[i] = float(np.isfinite(depth[detections.box_slices(i, frame.shape)]).mean())
        flags = np.where(np.isfinite(depth_mm), 0, int(Flag.NO_DEPTH)).astype(np.int64)
        return DepthSamples(depth_mm=depth_mm, valid_fraction=fill, pixel=pixel, flags=flags)


def preprocess(
    color: np.ndarray,
    size_hw: tuple[int, int],
    *,
    keep_aspect: bool,
    mean: tuple[float, float, float],
    std: tuple[float, float, float],
) -> tuple[np.ndarray, tuple[slice, slice]]:
    """(1, 3, H, W) float32 network input from an RGB uint8 image, and the rows and columns the image fills.

    Shrinking averages pixels (INTER_AREA), enlarging is bicubic. With `keep_aspect` the image is centred
    and the padding is 0 after normalisation (the mean colour).
    """
    h, w = color.shape[:2]
    th, tw = size_hw
    if keep_aspect:
        scale = min(th / h, tw / w)
        nh, nw = min(th, max(1, round(h * scale))), min(tw, max(1, round(w * scale)))
    else:
        nh, nw = th, tw
    if (nh, nw) != (h, w):
        shrink = nh * nw < h * w
        color = cv2.resize(color, (nw, nh), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_CUBIC)
    normalised = (color.astype(np.float32) * np.float32(1.0 / 255.0) - np.float32(mean)) / np.float32(std)
    top, left = (th - nh) // 2, (tw - nw) // 2
    blob = np.zeros((1, 3, th, tw), np.float32)
    blob[0, :, top : top + nh, left : left + nw] = normalised.transpose(2, 0, 1)
    return blob, (slice(top, top + nh), slice(left, left + nw))


class _DepthModel:
    """The onnxruntime session of a one-input image model with one relative-depth map out, checked on opening."""

    def __init__(self, config: MonocularOnnx.Config) -> None:
        import onnxruntime as ort

        self.config = config
        path = config.model.expanduser()
        path = path if path.is_absolute() else Path.cwd() / path
        if not path.is_file():
            raise ConfigError(f"{WHERE}.model: model file not found: {path}")
        options = ort.SessionOptions()
        options.intra_op_num_threads = config.threads
        options.log_severity_level = 3  # errors only: the optimiser's warnings mean nothing to a user
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy idle threads
        providers = execution_providers(config.providers, WHERE)
        try:
            self.session = ort.InferenceSession(str(path), sess_options=options, providers=providers)
        except Exception as exc:  # noqa: BLE001 - onnxruntime's errors derive from Exception only
            raise ConfigError(f"{WHERE}.model: {path} is not a usable ONNX model: {first_line(exc)}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            raise ConfigError(
                f"{WHERE}.model: expected one input image and one depth map out, {path.name} has inputs "
                f"{[i.name for i in inputs]} and outputs {[o.name for o in outputs]}"
            )
        if inputs[0].type != "tensor(float)":
            raise ConfigError(f"{WHERE}.model: expected a float32 image input, the model takes {inputs[0].type}")
        self.input_name = inputs[0].name
        self.input_hw = model_input_size(inputs[0].shape, config.input_size, WHERE)
        # A blank run gives the output's actual shape (dynamic exports declare none) and takes the
        # first-run cost out of the first frame.
        self.output_hw = _map_size(self._run(np.zeros((1, 3, *self.input_hw), np.float32)).shape)

    def _run(self, blob: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self.input_name: blob})[0]

    def relative_depth(self, color: np.ndarray) -> np.ndarray:
        """The network's map for one RGB frame, float32, resized back to the frame's size."""
        cfg = self.config
        blob, (rows, cols) = preprocess(color, self.input_hw, keep_aspect=cfg.keep_aspect, mean=cfg.mean, std=cfg.std)
        out = self._run(blob)
        oh, ow = _map_size(out.shape)
        raw = np.asarray(out, np.float32).reshape(oh, ow)
        ih, iw = self.input_hw
        # the image's part of the map (outputs may be smaller than the input)
        crop = raw[
            round(rows.start * oh / ih) : round(rows.stop * oh / ih),
            round(cols.start * ow / iw) : round(cols.stop * ow / iw),
        ]
        h, w = color.shape[:2]
        if crop.shape == (h, w):
            return crop
        return cv2.resize(crop, (w, h), interpolation=cv2.INTER_LINEAR)


def _map_size(shape: tuple[int, ...]) -> tuple[int, int]:
    """(H, W) of an output of shape [1, H, W] or [1, 1, H, W]; anything else is not one depth map."""
    if (len(shape) == 3 and shape[0] == 1) or (len(shape) == 4 and shape[:2] == (1, 1)):
        return int(shape[-2]), int(shape[-1])
    raise ConfigError(
        f"{WHERE}.model: the model's output has shape {list(shape)}; expected one relative-depth map, "
        "[1, H, W] or [1, 1, H, W]"
    )
