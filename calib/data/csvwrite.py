"""Writing a campaign as the CSV :func:`calib.data.csvread.load_csv` reads back (:func:`csv_text`)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pinocchio as pin

from ..exceptions import DataError
from .columns import DAY, ORIENTATION, ORIENTATION_STD, PAYLOAD, POINT, POSITION_STD, SESSION, calendar_date
from .measurements import Measurements


def csv_text(meas: Measurements) -> str:
    """A campaign as CSV text that :func:`load_csv` reads back (m, rad, 17 significant digits):
    the ``# written by calib`` line, the header (joint names, then ``x, y, z``, ``x1, y1, z1,
    ...`` for several markers, ``qx, qy, qz, qw`` for poses), the per-measurement std columns
    ``x_std, y_std, z_std`` [m] and ``rx_std, ry_std, rz_std`` [rad] when the campaign has them
    (``extras["position_std"]``, ``extras["orientation_std"]``: they weigh the fit), one line per
    pose (an empty cell for a marker not seen), then the ``session`` and ``day`` labels and the payload
    when the campaign has them. The other ``extras`` (a simulation's truth) are not written.

    Raises:
        DataError: a joint name that would be read back as a point or orientation column, a day label
            that would be read back as another (a date-time or a compact stamp: as its date).
    """
    from .._util.output import csv_mark_line

    clash = [n for n in meas.joint_names if POINT.match(n) or any(n in c for c in ORIENTATION.values())]
    if clash:
        raise DataError(f"joint name(s) {', '.join(map(repr, clash))} would be read back as point or "
                        "orientation columns; write an .npz instead")
    cols = list(meas.joint_names)
    K = meas.n_markers
    cols += ["x", "y", "z"] if K == 1 else [f"{a}{k}" for k in range(1, K + 1) for a in "xyz"]
    if meas.pose is not None and meas.position is None:
        cols += list(ORIENTATION["quaternion"])
    stds = [(name, names) for name, names in (("position_std", POSITION_STD),
                                               ("orientation_std", ORIENTATION_STD[0]))
            if meas.extras.get(name) is not None and (name == "position_std" or meas.pose is not None)]
    for _, names in stds:
        cols += list(names)
    if meas.session is not None:
        cols.append(SESSION)
    if meas.day is not None:
        _check_days_read_back(meas.day)
        cols.append(DAY)
    if meas.payload is not None:
        cols += list(PAYLOAD)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(cols)
    markers = meas.markers
    for i in range(len(meas)):
        row = [repr(float(v)) for v in meas.q[i]]
        row += ["" if np.isnan(v) else repr(float(v)) for v in markers[i].reshape(-1)]
        if meas.pose is not None and meas.position is None:
            qu = pin.Quaternion(meas.pose[i, :3, :3].copy())
            row += [repr(float(v)) for v in (qu.x, qu.y, qu.z, qu.w)]
        for name, _ in stds:
            row += [repr(float(v)) for v in np.asarray(meas.extras[name][i], float)]
        if meas.session is not None:
            row.append(str(meas.session[i]))
        if meas.day is not None:
            row.append(str(meas.day[i]))
        if meas.payload is not None:
            row += [repr(float(v)) for v in meas.payload[i]]
        w.writerow(row)
    return csv_mark_line(out.getvalue(), kind="campaign") + out.getvalue()


def _check_days_read_back(day) -> None:
    """Refuse day labels that a CSV would read back as other labels: a date-time or a compact stamp
    (read as its calendar date, :func:`calib.data.columns.calendar_date`), a malformed date."""
    for v in dict.fromkeys(str(d) for d in day.tolist()):
        try:
            back = calendar_date(v)
        except ValueError:
            back = "refused"
        if back not in (None, v):
            raise DataError(f"day label {v!r} would be read back from CSV as {back!r} (a day cell that is a date, a "
                            "date-time or a stamp of 8 or 14 digits is read as its calendar date); write an .npz, "
                            "or give the days as dates (YYYY-MM-DD)")
