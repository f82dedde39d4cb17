"""Calibration boards: their spec, and finding their corners in an image (ChArUco or plain chessboard).

Object points are in millimetres on the board plane (z = 0), x along the squares' rows, origin at the
board's outer corner (OpenCV's convention for both board kinds), so a pose from solvePnP has its
translation in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from fieldsize.errors import FieldsizeError

BoardKind = Literal["charuco", "chessboard"]


class BoardError(FieldsizeError):
    """The board spec is invalid, or the board was not found well enough to calibrate from."""


@dataclass(frozen=True)
class BoardSpec:
    kind: BoardKind = "charuco"
    squares: tuple[int, int] = (7, 5)  # squares along x (columns) and y (rows)
    square_mm: float = 40.0
    marker_mm: float = 30.0  # ChArUco only
    dictionary: str = "DICT_5X5_100"  # ChArUco only
    plate_margin_mm: float = 0.0  # the plain border of the plate the board is printed on, each side

    def __post_init__(self) -> None:
        if self.kind not in ("charuco", "chessboard"):
            raise BoardError(f"--board: expected charuco or chessboard, got '{self.kind}'")
        if min(self.squares) < 3:
            raise BoardError(f"--squares: a board needs at least 3x3 squares, got {self.squares[0]}x{self.squares[1]}")
        if self.plate_margin_mm < 0:
            raise BoardError(f"--plate-margin-mm: must not be negative, got {self.plate_margin_mm}")
        if not self.square_mm > 0:
            raise BoardError(f"--square-mm: must be positive, got {self.square_mm}")
        if self.kind == "charuco":
            if not 0 < self.marker_mm < self.square_mm:
                raise BoardError(f"--marker-mm: must be between 0 and the square size {self.square_mm}, "
                                 f"got {self.marker_mm}")
            if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
                raise BoardError(f"--dictionary: unknown ArUco dictionary '{self.dictionary}' (e.g. DICT_5X5_100)")

    def to_dict(self) -> dict[str, Any]:
        """The inverse of from_dict, for reports."""
        return {"kind": self.kind, "squares": list(self.squares), "square_mm": self.square_mm,
                "marker_mm": self.marker_mm, "dictionary": self.dictionary, "plate_margin_mm": self.plate_margin_mm}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BoardSpec:
        """From a scene JSON's 'board' entry (synth): squares as [x, y] or 'XxY', sizes in mm."""
        squares = d.get("squares", cls.squares)
        return cls(
            kind=d.get("kind", d.get("type", "charuco")),
            squares=parse_squares(squares) if isinstance(squares, str) else (int(squares[0]), int(squares[1])),
            square_mm=float(d.get("square_mm", cls.square_mm)),
            marker_mm=float(d.get("marker_mm", cls.marker_mm)),
            dictionary=str(d.get("dictionary", cls.dictionary)),
            plate_margin_mm=float(d.get("plate_margin_mm", 0.0)),
        )

    @property
    def size_mm(self) -> tuple[float, float]:
        return self.squares[0] * self.square_mm, self.squares[1] * self.square_mm

    @property
    def corner_count(self) -> int:
        return (self.squares[0] - 1) * (self.squares[1] - 1)

    def outline_mm(self, inset_mm: float = 0.0) -> np.ndarray:
        """The board's outer rectangle (4, 3) in board coordinates, shrunk by `inset_mm` on every side
        (grown where negative)."""
        w, h = self.size_mm
        a = inset_mm
        return np.array([[a, a, 0], [w - a, a, 0], [w - a, h - a, 0], [a, h - a, 0]], dtype=np.float64)

    def charuco_board(self) -> Any:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_mm, self.marker_mm, dictionary)

    def describe(self) -> str:
        text = f"{self.kind} {self.squares[0]}x{self.squares[1]} squares of {self.square_mm:g} mm"
        return text + (f", {self.marker_mm:g} mm {self.dictionary} markers" if self.kind == "charuco" else "")


def parse_squares(text: str) -> tuple[int, int]:
    """'7x5' -> (7, 5)."""
    parts = text.lower().replace("*", "x").split("x")
    try:
        x, y = (int(p) for p in parts)
    except ValueError:
        raise BoardError(f"--squares: expected COLUMNSxROWS such as 7x5, got '{text}'") from None
    return x, y


@dataclass(frozen=True)
class BoardView:
    """The board corners found in one image: object points (N, 3) mm and image points (N, 2) px."""

    name: str
    object_mm: np.ndarray
    image_px: np.ndarray

    def __len__(self) -> int:
        return int(self.object_mm.shape[0])


class BoardDetector:
    """Finds one board's inner corners in RGB or grey images; build once, call per image."""

    def __init__(self, spec: BoardSpec) -> None:
        self.spec = spec
        if spec.kind == "charuco":
            self._board = spec.charuco_board()
            self._charuco = cv2.aruco.CharucoDetector(self._board)
        else:
            cols, rows = spec.squares[0] - 1, spec.squares[1] - 1
            grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) + 1.0
            self._chessboard_mm = np.column_stack([grid * spec.square_mm, np.zeros(len(grid))])

    def detect(self, image: np.ndarray, name: str = "") -> BoardView | None:
        """The corners found, or None when the board is not in the image."""
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
        if self.spec.kind == "charuco":
            corners, ids, _, _ = self._charuco.detectBoard(gray)
            if ids is None or len(ids) < 4:
                return None
            obj, img = self._board.matchImagePoints(corners, ids)
            return BoardView(name, obj.reshape(-1, 3).astype(np.float64), img.reshape(-1, 2).astype(np.float64))
        pattern = (self.spec.squares[0] - 1, self.spec.squares[1] - 1)
        found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not found:
            return None
        return BoardView(name, self._chessboard_mm.copy(), corners.reshape(-1, 2).astype(np.float64))
