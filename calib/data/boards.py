"""Printed calibration boards: their corners' coordinates in the board frame, what OpenCV needs to
detect them, and their picture (what ``calib simulate --images`` renders and one prints).

The board frame: origin at the board's top-left outer corner (as printed, markers readable), x to
the right, y down, z into the board (away from a camera that sees it): OpenCV's convention, so that
a camera facing the board sees it with a rotation near the identity.

- ``charuco``: ``squares`` = columns x rows of chessboard squares, ``square`` their side [m],
  ``marker`` the ArUco markers' side [m] in the white squares, ``dictionary`` their OpenCV
  dictionary; the corners are the (columns - 1) x (rows - 1) inner corners, id = row * (columns - 1)
  + column, at ((column + 1) square, (row + 1) square, 0).
- ``chessboard``: the same inner corners, the top-left square black. A board whose column and row
  counts are both odd (or equal) looks the same turned by 180 degrees (or 90), so its detections
  could not be told apart from their turned copies: one count must be even, the other odd.
- ``circles``: OpenCV's asymmetric circle grid, ``squares`` = circles per row x rows, circle (row i,
  column j) at ((2 j + i mod 2) square, i square, 0); ``marker`` the circles' diameter [m]
  (default 0.7 square); an odd number of rows (an even one looks the same turned by 180 degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import DataError

CHARUCO, CHESSBOARD, CIRCLES = "charuco", "chessboard", "circles"
KINDS = (CHARUCO, CHESSBOARD, CIRCLES)
#: The largest square side accepted [m]: the largest boards printed (A0) have squares of about 0.12 m;
#: beyond this a size is likely in millimetres.
MAX_SQUARE = 0.5
#: The ArUco dictionaries OpenCV predefines, by name (``DICT_5X5_100`` ...).
DICTIONARIES = tuple(f"DICT_{n}X{n}_{k}" for n in (4, 5, 6, 7) for k in (50, 100, 250, 1000)) + (
    "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10", "DICT_APRILTAG_36h11")


@dataclass(frozen=True)
class Board:
    """A printed board (module docstring).

    Attributes:
        kind: :data:`CHARUCO`, :data:`CHESSBOARD` or :data:`CIRCLES`.
        squares: (columns, rows): of squares, or for circles of circles per row and rows.
        square: the square's side (circles: the grid's unit) [m].
        marker: ArUco markers' side (circles: the circles' diameter) [m], or None.
        dictionary: the ArUco dictionary's name (charuco), or None.

    Raises:
        DataError: a size in millimetres, a marker not smaller than its square, too few squares, an
            unknown dictionary or a dictionary with too few markers, a chessboard or circle grid that
            looks the same turned.
    """

    kind: str
    squares: tuple[int, int]
    square: float
    marker: float | None = None
    dictionary: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise DataError(f"board must be {', '.join(KINDS)}, got {self.kind!r}")
        cols, rows = (int(v) for v in self.squares)
        object.__setattr__(self, "squares", (cols, rows))
        if min(cols, rows) < 3:
            what = "circles" if self.kind == CIRCLES else "squares"
            raise DataError(f"a {self.kind} board needs at least 3 x 3 {what}"
                            f", got {cols}x{rows}")
        if not (np.isfinite(self.square) and self.square > 0):
            raise DataError(f"--square must be a length > 0 [m], got {self.square}")
        if self.square > MAX_SQUARE:
            raise DataError(f"--square {self.square:g} m is larger than any printed board's square (at most "
                            f"{MAX_SQUARE:g} m): millimetres given for metres? give it in metres "
                            f"({self.square / 1e3:g})")
        if self.kind == CHARUCO:
            self._check_charuco(cols, rows)
        elif self.marker is not None and not (0 < self.marker < self.square * (2 if self.kind == CIRCLES else 1)):
            raise DataError(f"--marker (the circles' diameter) must be > 0 and smaller than the circles' spacing, "
                            f"got {self.marker:g} m")
        if self.kind == CHESSBOARD and (cols % 2 == rows % 2):
            raise DataError(f"a {cols}x{rows} chessboard looks the same turned by {'90' if cols == rows else '180'} "
                            "degrees, so its corners' order is ambiguous: use one even and one odd count of squares "
                            f"(e.g. {cols + 1}x{rows}), or a ChArUco board")
        if self.kind == CIRCLES and rows % 2 == 0:
            raise DataError(f"an asymmetric circle grid of {rows} rows looks the same turned by 180 degrees: use an "
                            "odd "
                            f"number of rows (e.g. {cols}x{rows + 1})")

    def _check_charuco(self, cols: int, rows: int) -> None:
        if self.marker is None or self.dictionary is None:
            raise DataError("a charuco board needs --marker (the markers' side [m]) and --dictionary (e.g. "
                            "DICT_5X5_100)")
        if not 0 < self.marker < self.square:
            raise DataError(f"--marker {self.marker:g} m must be smaller than --square {self.square:g} m (both in "
                            "metres: the marker sits in a white square)")
        if self.dictionary not in DICTIONARIES:
            raise DataError(f"unknown ArUco dictionary {self.dictionary!r}; OpenCV's are {', '.join(DICTIONARIES)}")
        size = int(self.dictionary.split("_")[-1]) if self.dictionary.split("_")[-1].isdigit() else None
        need = (cols * rows) // 2
        if size is not None and size < need:
            raise DataError(f"a {cols}x{rows} charuco board has {need} markers, more than {self.dictionary}'s {size}")

    @property
    def points(self) -> np.ndarray:
        """The corners' (circles' centres') coordinates in the board frame, C x 3 [m], in the order of
        their ids (module docstring)."""
        cols, rows = self.squares
        s = self.square
        if self.kind == CIRCLES:
            return np.array([[(2 * j + i % 2) * s, i * s, 0.0] for i in range(rows) for j in range(cols)])
        return np.array([[(i + 1) * s, (j + 1) * s, 0.0] for j in range(rows - 1) for i in range(cols - 1)])

    @property
    def extent(self) -> tuple[float, float]:
        """The printed pattern's width and height [m] (circles: to the circles' outer edges)."""
        cols, rows = self.squares
        if self.kind == CIRCLES:
            d = self.diameter
            return (2 * cols - 1) * self.square + d, (rows - 1) * self.square + d
        return cols * self.square, rows * self.square

    @property
    def diameter(self) -> float:
        """The circles' diameter [m] (circles)."""
        return self.marker if self.marker is not None else 0.7 * self.square

    def to_dict(self) -> dict:
        return {"kind": self.kind, "squares": list(self.squares), "square": float(self.square),
                "marker": None if self.marker is None else float(self.marker), "dictionary": self.dictionary}

    @classmethod
    def from_dict(cls, d: dict) -> Board:
        return cls(d["kind"], tuple(d["squares"]), float(d["square"]), d.get("marker"), d.get("dictionary"))

    # -- OpenCV ---------------------------------------------------------------------------------
    def charuco(self):
        """OpenCV's ``CharucoBoard`` of this board."""
        import cv2

        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, _dictionary(self.dictionary))

    def picture(self, pixels_per_metre: float, margin: float) -> tuple[np.ndarray, float]:
        """The board's picture (uint8, white paper, about ``margin`` [m] of white around the pattern) at
        ``pixels_per_metre`` (ppm; a square should be a whole number of pixels), and ``o`` [m]: a board
        point (X, Y) is at the picture's pixel coordinates ((X - o) ppm - 0.5, (Y - o) ppm - 0.5), pixel
        centres at integers as in OpenCV."""
        import cv2

        w, h = self.extent
        m = int(round(margin * pixels_per_metre))
        W, H = int(round(w * pixels_per_metre)), int(round(h * pixels_per_metre))
        img = np.full((H + 2 * m, W + 2 * m), 255, np.uint8)
        if self.kind == CHARUCO:
            img[m : m + H, m : m + W] = self.charuco().generateImage((W, H), marginSize=0, borderBits=1)
        elif self.kind == CHESSBOARD:
            cols, rows = self.squares
            v, u = np.mgrid[0:H, 0:W]
            sq = self.square * pixels_per_metre
            black = ((np.floor((u + 0.5) / sq) + np.floor((v + 0.5) / sq)) % 2) == 0
            img[m : m + H, m : m + W][black] = 0
        else:
            r = 0.5 * self.diameter * pixels_per_metre
            for X, Y, _ in self.points:
                c = (m + (X + 0.5 * self.diameter) * pixels_per_metre - 0.5,
                     m + (Y + 0.5 * self.diameter) * pixels_per_metre - 0.5)
                # drawn with 8 bits of sub-pixel precision
                cv2.circle(img, (int(round(c[0] * 256)), int(round(c[1] * 256))), int(round(r * 256)), 0, -1,
                           cv2.LINE_AA, shift=8)
        origin = -m / pixels_per_metre - (0.5 * self.diameter if self.kind == CIRCLES else 0.0)
        return img, origin


def _dictionary(name: str):
    import cv2

    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
