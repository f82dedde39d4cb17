"""What the ONNX detectors share: options, session, letterbox, NMS, class names and filters, results.

A subclass says how its network's output is laid out (`_check_layout`), how to prepare the image
(`_preprocess`) and how to turn the output into boxes in network-input pixels (`_decode`); this base
does the rest. Everything that can go wrong with a model file (missing, not ONNX, wrong layout, class
names that do not fit) is found when the detector is built, so a profile fails before a survey starts.

With the `tiles` option a large frame is cut into overlapping tiles, each run through the network at
its own letterbox, and the boxes of all tiles are merged (`_tiles`).

Boxes are continuous coordinates in which the network input spans [0, width] x [0, height]; mapped
back through the letterbox they are the original frame's pixel-edge coordinates directly.
"""

from __future__ import annotations

import abc
import ast
import difflib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import cv2
import numpy as np
from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError
from typing_extensions import Self

from fieldsize.errors import ConfigError
from fieldsize.protocols import PluginConfig
from fieldsize_builtin._onnx_runtime import execution_providers, first_line, model_input_size
from fieldsize_builtin.detectors import _tiles
from fieldsize_builtin.detectors._nms import greedy_keep
from fieldsize_builtin.detectors._tiles import TileOptions
from fieldsize.types import Detections, Flag, Frame

WHERE = "detector.options"
_MAX_NMS_CANDIDATES = 4096  # the best-scoring boxes NMS looks at; more only happens with a near-zero threshold
_INPUT_DTYPES = {"tensor(float)": np.float32, "tensor(float16)": np.float16}


def _existing_file(value: Path | None, what: str) -> Path | None:
    """The path with ~ expanded and made absolute against the current directory; it must be a file."""
    if value is None:
        return None
    path = Path(os.path.abspath(Path(value).expanduser()))  # from the current directory, '..' folded
    if not path.is_file():
        raise PydanticCustomError("file_not_found", "{what} file not found: {path}", {"what": what, "path": str(path)})
    return path


class OnnxDetectorConfig(PluginConfig):
    """Options every ONNX detector has."""

    model: Path = Field(
        description="The .onnx model file; in a profile a relative path is taken from the profile's folder, ~ and "
        "$VARIABLES are expanded."
    )
    providers: Literal["auto", "cpu", "cuda"] = Field(
        "auto",
        description="onnxruntime execution provider: auto = CUDA when onnxruntime-gpu offers it, else CPU.",
    )
    threads: int = Field(0, ge=0, le=256, description="Intra-op threads of onnxruntime (0 = its own choice).")
    input_size: tuple[int, int] | None = Field(
        None,
        description="Network input [height, width] for a model exported with a dynamic input size (multiples "
        "of 32); a model with a fixed size uses its own.",
    )
    confidence_threshold: float = Field(0.25, ge=0.0, le=1.0, description="Lowest detection score kept.")
    iou_threshold: float = Field(
        0.45, ge=0.0, le=1.0, description="Non-maximum suppression: a box overlapping a better one more is dropped."
    )
    class_agnostic_nms: bool = Field(
        False, description="Suppress overlapping boxes across classes too (default: only within a class)."
    )
    max_detections: int = Field(300, ge=1, le=10_000, description="Most detections kept per frame, best first.")
    classes: list[int | str] | None = Field(
        None, min_length=1, description="Keep only these classes, by name or id, e.g. [apple, orange] (default: all)."
    )
    class_names: list[str] | None = Field(
        None, min_length=1, description="Class names in id order; replace the names the model carries."
    )
    class_names_file: Path | None = Field(
        None,
        description="A text file of class names, one per line in id order (blank lines ignored); replaces the "
        "names the model carries.",
    )
    tiles: Literal["off", "auto"] | TileOptions = Field(
        "off",
        description="Tiled inference for frames much larger than the network input: off; auto = tiles of the "
        "input size at native resolution overlapping by 0.2 plus the whole frame, when a frame side exceeds "
        "1.5x the input's; or {size: PX, overlap: FRACTION, global_pass: true}.",
    )
    edge_margin_px: float = Field(
        1.0, ge=0.0, le=100.0, description="Flag edge_cut when a box comes within this many pixels of the border."
    )

    @field_validator("model")
    @classmethod
    def _model_exists(cls, value: Path) -> Path:
        return _existing_file(value, "model")  # type: ignore[return-value]

    @field_validator("class_names_file")
    @classmethod
    def _names_file_exists(cls, value: Path | None) -> Path | None:
        return _existing_file(value, "class names")

    @field_validator("input_size")
    @classmethod
    def _multiple_of_32(cls, value: tuple[int, int] | None) -> tuple[int, int] | None:
        if value is not None and any(v < 32 or v > 4096 or v % 32 for v in value):
            raise ValueError(f"height and width must be multiples of 32 from 32 to 4096, got {list(value)}")
        return value

    @model_validator(mode="after")
    def _one_names_source(self) -> Self:
        if self.class_names is not None and self.class_names_file is not None:
            raise ValueError("give class_names or class_names_file, not both")
        return self


@dataclass(frozen=True)
class Letterbox:
    """How an image was placed in the network input: input = original * scale + pad."""

    scale: float
    pad_x: int
    pad_y: int

    def to_input(self, xyxy: np.ndarray) -> np.ndarray:
        return np.asarray(xyxy, np.float64) * self.scale + np.array([self.pad_x, self.pad_y] * 2, np.float64)

    def to_original(self, xyxy: np.ndarray) -> np.ndarray:
        return (np.asarray(xyxy, np.float64) - np.array([self.pad_x, self.pad_y] * 2, np.float64)) / self.scale


def letterbox(
    image: np.ndarray, size_hw: tuple[int, int], *, center: bool, pad_value: int = 114
) -> tuple[np.ndarray, Letterbox]:
    """Resize keeping the aspect ratio to fit `size_hw`, pad the rest with `pad_value`.

    Centred, the padding is split as Ultralytics' LetterBox splits it (the odd pixel goes right and
    bottom); otherwise the image sits at the top-left corner as YOLOX's preprocessing puts it.
    """
    h, w = image.shape[:2]
    th, tw = size_hw
    scale = min(th / h, tw / w)
    nw, nh = min(tw, round(w * scale)), min(th, round(h * scale))
    if (nw, nh) != (w, h):
        image = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    left, top = (round((tw - nw) / 2 - 0.1), round((th - nh) / 2 - 0.1)) if center else (0, 0)
    canvas = np.full((th, tw, image.shape[2]), pad_value, np.uint8)
    canvas[top : top + nh, left : left + nw] = image
    return canvas, Letterbox(scale, left, top)


def to_blob(image: np.ndarray, *, bgr: bool, unit_range: bool, dtype: type) -> np.ndarray:
    """(1, 3, H, W) network input from an RGB uint8 image: channel order, then 0-1 or 0-255 values."""
    channels = image[..., ::-1] if bgr else image
    blob = np.ascontiguousarray(channels.transpose(2, 0, 1)[None], dtype=np.float32)
    if unit_range:
        blob *= np.float32(1.0 / 255.0)
    return blob.astype(dtype, copy=False)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of every box in `a` (N, 4) with every box in `b` (M, 4), xyxy."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0.0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0.0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0.0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def nms(
    xyxy: np.ndarray,
    scores: np.ndarray,
    class_id: np.ndarray,
    iou_threshold: float,
    *,
    class_agnostic: bool = False,
    max_detections: int | None = None,
) -> np.ndarray:
    """Indices of the boxes greedy non-maximum suppression keeps, best score first.

    A box is dropped when its IoU with a better kept box is above `iou_threshold` (and, unless
    `class_agnostic`, that box has the same class).
    """
    order = np.argsort(-scores, kind="stable")[:_MAX_NMS_CANDIDATES]
    boxes = xyxy[order]
    overlaps = iou_matrix(boxes, boxes) > iou_threshold
    if not class_agnostic:
        ids = class_id[order]
        overlaps &= ids[:, None] == ids[None, :]
    return greedy_keep(order, overlaps, max_detections)


def read_names_file(path: Path) -> list[str]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{WHERE}.class_names_file: cannot read {path}: {exc}") from None
    names = [line.strip() for line in lines if line.strip()]
    if not names:
        raise ConfigError(f"{WHERE}.class_names_file: {path} holds no class names")
    return names


def parse_ultralytics_names(text: str) -> list[str]:
    """Class names from Ultralytics' `names` metadata: a dict literal {0: 'person', ...} (or a list)."""
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        value = None
    if isinstance(value, dict) and all(isinstance(k, int) for k in value):
        if sorted(value) == list(range(len(value))):
            return [str(value[i]) for i in range(len(value))]
    elif isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    raise ConfigError(
        f"{WHERE}.model: the model's 'names' metadata is not a list of class names in id order "
        f"({text[:60]!r}); give class_names or class_names_file"
    )


def class_filter(classes: list[int | str], names: list[str]) -> np.ndarray:
    """Sorted class ids of a `classes` option (names or ids), checked against the model's names."""
    ids = set()
    for c in classes:
        if isinstance(c, int):
            if not 0 <= c < len(names):
                raise ConfigError(f"{WHERE}.classes: class id {c} is out of range; the model has {len(names)} classes")
            ids.add(c)
        elif c in names:
            ids.add(names.index(c))
        else:
            close = difflib.get_close_matches(c, names, n=3)
            hint = f"did you mean {', '.join(repr(n) for n in close)}?" if close else f"names: {', '.join(names[:20])}"
            raise ConfigError(f"{WHERE}.classes: unknown class {c!r} ({hint})")
    return np.array(sorted(ids), np.int64)


class OnnxModel:
    """An onnxruntime session of a one-input image model with `n_outputs` outputs, checked when it is opened."""

    def __init__(
        self,
        config: OnnxDetectorConfig,
        n_outputs: int = 1,
        expects: str = "an image model with one input and one output",
    ) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = config.threads
        options.log_severity_level = 3  # errors only: the optimiser's warnings mean nothing to a user
        path = config.model
        providers = execution_providers(config.providers, WHERE)
        try:
            self.session = ort.InferenceSession(str(path), sess_options=options, providers=providers)
        except Exception as exc:  # onnxruntime's errors derive from Exception only
            raise ConfigError(f"{WHERE}.model: {path} is not a usable ONNX model: {first_line(exc)}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != n_outputs:
            raise ConfigError(
                f"{WHERE}.model: expected {expects}, {path.name} has "
                f"inputs {[i.name for i in inputs]} and outputs {[o.name for o in outputs]}"
            )
        self.input_name, self.output_names = inputs[0].name, [o.name for o in outputs]
        self.output_name = self.output_names[0]
        self.input_dtype = self._input_dtype(inputs[0].type)
        self.input_hw = model_input_size(inputs[0].shape, config.input_size, WHERE)
        self.metadata: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map)
        # One run on a blank image gives the outputs' actual shapes (dynamic exports declare none) and
        # takes the first-run cost out of the first frame.
        try:
            blank = self.run_all(np.zeros((1, 3, *self.input_hw), self.input_dtype))
            self.output_shapes = [tuple(o.shape) for o in blank]
            self.output_shape = self.output_shapes[0]
        except Exception as exc:
            raise ConfigError(f"{WHERE}.model: {path.name} fails on a blank image: {first_line(exc)}") from None

    def _input_dtype(self, onnx_type: str) -> type:
        if onnx_type not in _INPUT_DTYPES:
            raise ConfigError(f"{WHERE}.model: expected a float or float16 image input, the model takes {onnx_type}")
        return _INPUT_DTYPES[onnx_type]

    def run(self, blob: np.ndarray) -> np.ndarray:
        return self.session.run([self.output_name], {self.input_name: blob})[0]

    def run_all(self, blob: np.ndarray) -> list[np.ndarray]:
        """Every output, in the model's order."""
        return self.session.run(self.output_names, {self.input_name: blob})


class OnnxDetector(abc.ABC):
    """Template of a single-output ONNX detector; subclasses give Config, layout, preprocessing, decoding."""

    Config: ClassVar[type[OnnxDetectorConfig]] = OnnxDetectorConfig
    config: OnnxDetectorConfig
    _n_outputs: ClassVar[int] = 1  # a subclass with more outputs says how many and what they are
    _expects: ClassVar[str] = "an image model with one input and one output"

    def __init__(self, config: OnnxDetectorConfig) -> None:
        self.config = config
        self.model = OnnxModel(config, self._n_outputs, self._expects)
        self.num_classes = self._check_layout(self.model.output_shape)
        self.class_names = self._resolve_names()
        self._keep_classes = None if config.classes is None else class_filter(config.classes, self.class_names)

    # -- what a subclass provides

    @abc.abstractmethod
    def _check_layout(self, shape: tuple[int, ...]) -> int:
        """Raise ConfigError unless the output has this detector's layout; return the number of classes."""

    def _model_names(self) -> list[str] | None:
        """Class names stored in the model, if its exporter stores them."""
        return None

    @abc.abstractmethod
    def _preprocess(self, rgb: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        """The network input blob (in the model's input dtype) and where the frame sits in it."""

    @abc.abstractmethod
    def _decode(self, output: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xyxy in network-input pixels, score, class id) of every candidate, before any filtering."""

    # -- shared

    def _resolve_names(self) -> list[str]:
        config = self.config
        if config.class_names is not None:
            names, where = list(config.class_names), "class_names"
        elif config.class_names_file is not None:
            names, where = read_names_file(config.class_names_file), "class_names_file"
        else:
            names, where = self._model_names() or [f"class{i}" for i in range(self.num_classes)], "model"
        if len(names) != self.num_classes:
            raise ConfigError(
                f"{WHERE}.{where}: {len(names)} class names for a model with {self.num_classes} classes"
            )
        return names

    def detect(self, frame: Frame) -> Detections:
        passes = _tiles.plan(self.config.tiles, frame.shape, self.model.input_hw)
        if passes is None:
            xyxy, score, class_id = self._run(frame.color)
            return self._detections(xyxy, score, class_id, frame.shape)
        return self._detect_tiled(frame, *passes)

    def _run(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xyxy in the image's pixels, score, class id) after the filters and NMS, best first."""
        blob, box = self._preprocess(rgb)
        xyxy, score, class_id = self._decode(self.model.run(blob))
        best = self._select(xyxy, score, class_id)
        return box.to_original(xyxy[best]), score[best], class_id[best]

    def _select(self, xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray) -> np.ndarray:
        """Indices of the candidates the confidence threshold, class filter and NMS keep, best first."""
        keep = score >= self.config.confidence_threshold
        if self._keep_classes is not None:
            keep &= np.isin(class_id, self._keep_classes)
        kept = np.flatnonzero(keep)
        best = nms(
            xyxy[kept],
            score[kept],
            class_id[kept],
            self.config.iou_threshold,
            class_agnostic=self.config.class_agnostic_nms,
            max_detections=self.config.max_detections,
        )
        return kept[best]

    def _detect_tiled(self, frame: Frame, tiles: list[_tiles.Rect], global_pass: bool) -> Detections:
        """Each tile at its own letterbox (and the whole frame when `global_pass`), merged across passes."""
        h, w = frame.shape
        parts = []
        for tile in [*tiles, *([None] if global_pass else [])]:
            x0, y0, x1, y1 = tile or (0, 0, w, h)
            xyxy, score, class_id = self._run(frame.color[y0:y1, x0:x1])
            xyxy = np.clip(xyxy, 0.0, [x1 - x0, y1 - y0] * 2) + [x0, y0, x0, y0]
            parts.append((xyxy, score, class_id, _tiles.seam_cut(xyxy, tile, (h, w))))
        xyxy, score, class_id, cut = (np.concatenate(p) for p in zip(*parts))
        c = self.config
        best = _tiles.merge(
            xyxy,
            score,
            class_id,
            cut,
            c.iou_threshold,
            class_agnostic=c.class_agnostic_nms,
            max_detections=c.max_detections,
        )
        best = best[np.argsort(-score[best], kind="stable")]
        return self._detections(xyxy[best], score[best], class_id[best], (h, w))

    def _detections(
        self,
        xyxy: np.ndarray,
        score: np.ndarray,
        class_id: np.ndarray,
        shape: tuple[int, int],
        mask: np.ndarray | None = None,
    ) -> Detections:
        """Detections of frame boxes (clipped, edge cuts flagged), with the (N, H, W) masks of a segmenter."""
        h, w = shape
        xyxy = np.clip(xyxy, 0.0, [w, h, w, h])
        inside = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])  # boxes wholly in the padding vanish
        xyxy, score, class_id = xyxy[inside], score[inside], class_id[inside]
        mask = None if mask is None else mask[inside]
        if not len(xyxy):
            return Detections.empty()
        m = self.config.edge_margin_px
        edge = (xyxy[:, 0] <= m) | (xyxy[:, 1] <= m) | (xyxy[:, 2] >= w - m) | (xyxy[:, 3] >= h - m)
        return Detections(
            xyxy=xyxy,
            confidence=score.astype(np.float64),
            class_id=class_id.astype(np.int64),
            class_name=np.array([self.class_names[i] for i in class_id], dtype=object),
            flags=np.where(edge, int(Flag.EDGE_CUT), 0).astype(np.int64),
            mask=mask,
        )
