"""Calibration boards (chessboard, ChArUco): the SPEC syntax, object points in the board frame K, detection.

SPEC: ``chessboard:COLSxROWS:SQUARE_M`` (inner corners) or
``charuco:SQUARES_XxSQUARES_Y:SQUARE_M:MARKER_M:DICT_NAME`` (e.g. ``charuco:8x6:0.03:0.022:DICT_5X5_100``).
Object points follow OpenCV's convention (frame K: origin at the first corner, x along the columns,
y along the rows, z = 0 on the board), in metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)  # as OpenCV's own test


@dataclass(frozen=True)
class BoardSpec:
    kind: Literal["chessboard", "charuco"]
    cols: int  # chessboard: inner corners per row; charuco: squares along x
    rows: int  # chessboard: inner corners per column; charuco: squares along y
    square_m: float
    marker_m: float = 0.0
    dictionary: str = ""

    @staticmethod
    def parse(spec: str) -> BoardSpec:
        """Parse a SPEC string; ValueError naming what is wrong."""
        parts = spec.strip().split(":")
        kind = parts[0].lower()
        usage = "expected chessboard:COLSxROWS:SQUARE_M or charuco:SQUARES_XxSQUARES_Y:SQUARE_M:MARKER_M:DICT_NAME"
        if kind not in ("chessboard", "charuco") or len(parts) != (3 if kind == "chessboard" else 5):
            raise ValueError(f"malformed board spec {spec!r}: {usage}")
        m = re.fullmatch(r"(\d+)[xX](\d+)", parts[1])
        if not m:
            raise ValueError(f"malformed board size {parts[1]!r} in {spec!r}: expected e.g. 9x6")
        cols, rows = int(m.group(1)), int(m.group(2))
        try:
            square = float(parts[2])
            marker = float(parts[3]) if kind == "charuco" else 0.0
        except ValueError:
            raise ValueError(f"malformed board spec {spec!r}: sizes must be numbers in metres") from None
        if not (square > 0 and np.isfinite(square)) or (kind == "charuco" and not (0 < marker < square)):
            raise ValueError(f"board spec {spec!r}: need square > 0 (and 0 < marker < square for ChArUco)")
        if cols < 2 or rows < 2 or cols > 100 or rows > 100:
            raise ValueError(f"board spec {spec!r}: need 2 x 2 .. 100 x 100 (corners or squares)")
        if square > 10:
            raise ValueError(f"board spec {spec!r}: a {square:g} m square is not a calibration board (sizes in metres)")
        dictionary = ""
        if kind == "charuco":
            dictionary = parts[4].upper()
            if not (dictionary.startswith("DICT_") and isinstance(getattr(cv2.aruco, dictionary, None), int)):
                raise ValueError(f"board spec {spec!r}: unknown ArUco dictionary {parts[4]!r} (e.g. DICT_5X5_100)")
        return BoardSpec(kind, cols, rows, square, marker, dictionary)  # type: ignore[arg-type]

    def __str__(self) -> str:
        if self.kind == "chessboard":
            return f"chessboard:{self.cols}x{self.rows}:{self.square_m:g}"
        return f"charuco:{self.cols}x{self.rows}:{self.square_m:g}:{self.marker_m:g}:{self.dictionary}"

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows if self.kind == "chessboard" else (self.cols - 1) * (self.rows - 1)

    def object_points(self) -> np.ndarray:
        """(n_corners, 3) float32 corner positions p_KC in the board frame K (metres)."""
        if self.kind == "chessboard":
            grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        else:
            grid = np.mgrid[1 : self.cols, 1 : self.rows].T.reshape(-1, 2)
        pts = np.zeros((len(grid), 3), np.float32)
        pts[:, :2] = grid * self.square_m
        return pts

    def charuco_board(self):  # type: ignore[no-untyped-def]
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, d)


@dataclass(frozen=True)
class Detection:
    """Board corners found in one image: pixel positions (m, 2) and their corner indices (m,)."""

    corners_px: np.ndarray
    ids: np.ndarray

    def object_points(self, board: BoardSpec) -> np.ndarray:
        return board.object_points()[self.ids]


def detect(gray: np.ndarray, board: BoardSpec, subpix_half_window_px: int = 5) -> Detection | None:
    """Find the board; refine chessboard corners with cornerSubPix. None when not found.

    ChArUco views may be partial (any >= 4 corners); a chessboard must be seen whole.
    """
    if gray.ndim == 3:
        gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
    if board.kind == "chessboard":
        ok, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows))
        if not ok:
            return None
        w = subpix_half_window_px
        corners = cv2.cornerSubPix(gray, corners, (w, w), (-1, -1), SUBPIX_CRITERIA)
        return Detection(corners.reshape(-1, 2).astype(np.float32), np.arange(board.n_corners))
    detector = cv2.aruco.CharucoDetector(board.charuco_board())
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
    if ch_ids is None or len(ch_ids) < 4:
        return None
    return Detection(ch_corners.reshape(-1, 2).astype(np.float32), ch_ids.ravel().astype(np.int64))
