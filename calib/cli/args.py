"""The command line's argument values: argparse types that refuse a bad value in one line, and what
the commands share (the robot, the CSV reading options). Nothing here loads the numerical stack at
import: ``calib --help`` stays fast."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


def length(v: float) -> str:
    """A length [m] in the unit its magnitude reads best in (m, mm, um, nm)."""
    from .._util.text import length

    return length(v)


def int_at_least(minimum: int, what: str):
    """argparse type: an integer >= ``minimum``, refused with ``expected <what>``."""

    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}")
        return v

    return parse


positive_int = int_at_least(1, "a positive integer")
nonneg_int = int_at_least(0, "an integer >= 0")


#: Largest campaign ``simulate`` writes (poses, or grid points).
MAX_POSES = 1_000_000


def pose_count(s: str) -> int:
    v = positive_int(s)
    if v > MAX_POSES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_POSES} poses, got {s!r}")
    return v


def noise(s: str) -> float:
    v = nonneg_float(s)
    if v >= 1.0:
        raise argparse.ArgumentTypeError(f"expected a noise below 1 m (in metres), got {s!r}")
    return v


def nonneg_float(s: str) -> float:
    import numpy as np

    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not np.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {s!r}")
    return v


def positive_float(s: str) -> float:
    import numpy as np

    try:
        v = float(s)
    except ValueError:
        v = float("nan")
    if not np.isfinite(v) or v <= 0:  # one message for 0 and -1 alike
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {s!r}")
    return v


def board_squares(s: str) -> tuple[int, int]:
    """``CxR``: a board's columns and rows (at least 3 each)."""
    try:
        counts = tuple(int(c) for c in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected columns x rows such as 7x5, got {s!r}") from None
    if len(counts) != 2 or min(counts) < 3 or max(counts) > 100:
        raise argparse.ArgumentTypeError(f"expected columns x rows between 3 and 100 such as 7x5, got {s!r}")
    return counts


def sigma(s: str) -> float:
    """argparse type: an instrument's noise [m], at least :data:`calib.data.measurements.MIN_STD`
    (finer than any instrument measures: a zero placeholder or a unit mistake)."""
    from ..data.measurements import MIN_STD

    v = positive_float(s)
    if v < MIN_STD:
        raise argparse.ArgumentTypeError(f"expected a noise of at least {MIN_STD:g} m (finer than any instrument "
                                         f"measures: a unit mistake?), got {s!r}")
    return v


def grid(s: str) -> tuple[int, ...]:
    import numpy as np

    try:
        counts = tuple(int(c) for c in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected counts such as 6x6x1, got {s!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"expected positive counts such as 6x6x1, got {s!r}")
    if np.prod(counts, dtype=float) > MAX_POSES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_POSES} grid points, got {s!r}")
    return counts


def vector3(s: str) -> np.ndarray:
    import numpy as np

    try:
        v = np.array([float(c) for c in s.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,z in metres, got {s!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.abs(v).max() > 10.0:
        raise argparse.ArgumentTypeError(f"expected x,y,z in metres (within 10 m), got {s!r}")
    return v


def delimiter(s: str) -> str:
    from ..data.dialect import parse_delimiter
    from ..exceptions import DataError

    try:
        return parse_delimiter(s)
    except DataError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def euler(s: str) -> str:
    from ..data.columns import check_euler
    from ..exceptions import DataError

    try:
        return check_euler(s)
    except DataError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def column(s: str) -> tuple[str, str]:
    key, eq, name = (p.strip() for p in s.partition("="))
    if not eq or not key or not name:
        raise argparse.ArgumentTypeError(f"expected KEY=NAME (e.g. x=measurement_x), got {s!r}")
    return key, name


def reading_options(args) -> dict:
    """The reading options the command line gives (those not given left out)."""
    from ..data.dialect import read_column_map

    columns = read_column_map(args.columns) if args.columns else {}
    columns.update(dict(args.column or ()))
    given = {"joint_angles": args.joint_angles, "delimiter": args.delimiter, "decimal": args.decimal,
             "columns": columns or None, "euler": args.euler}
    return {k: v for k, v in given.items() if v is not None}


def note_ignored(meas) -> None:
    if meas.ignored_columns:
        print(f"note: ignored columns {', '.join(meas.ignored_columns)} (neither measurements nor joints of the "
              "robot)", file=sys.stderr)


def load_robot_of(args):
    from ..robot import load_robot

    return load_robot(args.urdf, tool=args.tool) if args.urdf else load_robot(robot=args.robot, tool=args.tool)


def robot_file(args):
    """The URDF file the command reads: ``--urdf``, or the one ``--robot`` names (an input too)."""
    if args.urdf:
        return args.urdf
    from ..robot import known_robots

    return known_robots().get(args.robot)


def float_list(s: str) -> np.ndarray:
    """argparse type: comma-separated finite numbers."""
    import numpy as np

    try:
        v = np.array([float(c) for c in s.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {s!r}") from None
    if not np.all(np.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {s!r}")
    return v


def _numbers(s: str, what: str) -> list[float]:
    import numpy as np

    try:
        v = [float(c) for c in s.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}") from None
    if not all(np.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected finite numbers ({what}), got {s!r}")
    return v


def payload(s: str) -> np.ndarray:
    """argparse type: ``M`` or ``M,x,y,z`` (mass [kg] >= 0, centre of mass [m] in the tool link's frame)."""
    import numpy as np

    v = _numbers(s, "M [kg] or M,x,y,z [m]")
    if len(v) not in (1, 4) or v[0] < 0:
        raise argparse.ArgumentTypeError(f"expected M [kg] >= 0 or M,x,y,z [m], got {s!r}")
    return np.array(v + [0.0, 0.0, 0.0] if len(v) == 1 else v)


def gravity(s: str) -> np.ndarray:
    """argparse type: the gravity vector gx,gy,gz [m/s^2] (its norm within 1 and 100)."""
    import numpy as np

    v = np.array(_numbers(s, "gx,gy,gz [m/s^2]"))
    if v.shape != (3,) or not 1.0 <= np.linalg.norm(v) <= 100.0:
        raise argparse.ArgumentTypeError(f"expected gx,gy,gz [m/s^2] (e.g. 0,0,-9.81), got {s!r}")
    return v


def mass_range(s: str) -> tuple[float, float]:
    """argparse type: ``LO,HI`` [kg], 0 <= LO <= HI."""
    v = _numbers(s, "LO,HI [kg]")
    if len(v) != 2 or not 0 <= v[0] <= v[1]:
        raise argparse.ArgumentTypeError(f"expected LO,HI [kg] with 0 <= LO <= HI, got {s!r}")
    return v[0], v[1]


def terms(s: str) -> str:
    """argparse type: ``compliance``, ``harmonics``, both comma-separated, or ``none``."""
    from ..exceptions import DataError
    from ..model.jointterms import parse_kinds

    try:
        parse_kinds(s)
    except DataError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return s


def joint_values(s: str) -> dict[str, float]:
    """argparse type: ``joint=value,...``."""
    out = {}
    for part in s.split(","):
        name, eq, value = (p.strip() for p in part.partition("="))
        try:
            out[name] = float(value)
        except ValueError:
            name = ""
        if not eq or not name:
            raise argparse.ArgumentTypeError(f"expected JOINT=VALUE,... (e.g. elbow_joint=8e-6), got {s!r}")
    return out
