"""Fleets: one robot model, many campaigns (a cell of identical arms, or a robot re-measured), identified
in parallel processes.

``calib identify --data FOLDER --out OUT [--jobs N]`` runs :func:`identify_fleet`: every ``*.npz`` and
``*.csv`` of FOLDER is one campaign, identified as ``calib identify`` would (same options), in a pool
of N processes (``concurrent.futures``, spawned, one BLAS thread each so that N processes use N
cores). OUT holds one calibration folder per campaign (named after the file) and ``fleet.csv``, the
summary table; it is written atomically like every calib output. A campaign that fails does not stop
the others: its row says why. For more machines than one, hand :func:`identify_campaign` to an
existing distributed engine (Ray, Dask: docs/performance.md); calib has no scheduler of its own.
"""

from __future__ import annotations

import csv
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from ..exceptions import CalibError, InputFileError

#: Campaign files a fleet folder may hold.
SUFFIXES = (".npz", ".csv")
SUMMARY = "fleet.csv"


@dataclass(frozen=True)
class CampaignRow:
    """One line of the fleet summary (lengths in m)."""

    campaign: str
    poses: int | None
    model: str | None  #: the model and its joint-space terms: full, full+compliance, offsets+compliance+harmonics
    rms_before: float | None
    rms_after: float | None
    seconds: float
    status: str
    warnings: str = ""  #: what ``calib identify`` would print as warnings and notes, "; "-joined


def campaign_files(folder: str | Path) -> list[Path]:
    """The campaign files of a fleet folder, sorted.

    Raises:
        InputFileError: not a folder, or no ``.npz``/``.csv`` file in it.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(folder, "is not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file())
    if not files:
        raise InputFileError(folder, f"is a folder holding no campaign file ({', '.join(SUFFIXES)}): give a data "
                                     "file, or a folder of them (a fleet)")
    stems = [p.stem for p in files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise InputFileError(folder, f"two campaigns would share the output folder {dup[0]!r} (e.g. .npz and .csv)")
    return files


def identify_campaign(robot_source: dict, data: str | Path, out: str | Path, options: dict) -> CampaignRow:
    """Identify one campaign and write its calibration folder; a :class:`CampaignRow`, never raises
    for bad data (the row's status says ``error: ...``).

    Args:
        robot_source: ``calib.load_robot`` keywords (``urdf`` or ``robot``, and ``tool``).
        data: the campaign file.
        out: its calibration folder (must not exist).
        options: :data:`calib.data.columns.READING_OPTIONS` (reading) and
            :func:`calib.identification.identify_checked` keywords.
    """
    from .._util.files import check_input_file
    from ..calibration import save_calibration
    from ..data.columns import READING_OPTIONS
    from ..data.npz import load_measurements
    from ..identification.checked import identify_checked
    from ..robot import load_robot

    t0 = time.perf_counter()
    name = Path(data).stem
    opts = dict(options)
    reading = {"units": opts.pop("units", "m"), "angles": opts.pop("angles", "rad")}
    for k in READING_OPTIONS[2:]:  # given only when not the default
        v = opts.pop(k, None)
        if v is not None:
            reading[k] = v
    try:
        robot = load_robot(**robot_source)
        meas = load_measurements(check_input_file(data), robot=robot, **reading)
        warnings: list[str] = []
        result = identify_checked(robot, meas, warn=warnings.append, **opts)
        result.data_options = reading
        save_calibration(out, robot, result)
    except CalibError as e:
        return CampaignRow(name, None, None, None, None, time.perf_counter() - t0, f"error: {e}")
    kinds = sorted({"compliance" if t["term"] == "compliance" else "harmonics" for t in result.joint_terms})
    return CampaignRow(name, len(meas), "+".join([result.model, *kinds]), result.rms_before, result.rms_after,
                       time.perf_counter() - t0, "ok", "; ".join(warnings))


def identify_fleet(robot_source: dict, folder: str | Path, out: str | Path, options: dict, jobs: int | None = None,
                   force: bool = False) -> list[CampaignRow]:
    """Identify every campaign of ``folder`` in ``jobs`` processes (default: the cores) and write
    ``out`` (module docstring).

    Raises:
        InputFileError: no campaign in ``folder``.
        OutputExistsError, OutputError: as for every calib output folder.
    """
    from .._util.output import write_folder

    files = campaign_files(folder)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(files)))
    rows: list[CampaignRow] = []

    def write(tmp: Path) -> None:
        specs = [(robot_source, str(f), str(tmp / f.stem), options) for f in files]
        if jobs == 1:
            rows.extend(identify_campaign(*s) for s in specs)
        else:
            saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
            os.environ.update(dict.fromkeys(saved, "1"))  # inherited by the spawned workers only
            try:
                with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
                    rows.extend(pool.map(identify_campaign, *zip(*specs, strict=True)))
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        with open(tmp / SUMMARY, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=list(CampaignRow.__dataclass_fields__))
            w.writeheader()
            for r in rows:
                w.writerow(asdict(r))

    write_folder(out, write, force=force, kind="fleet")
    return rows


def table(rows: list[CampaignRow]) -> str:
    """The summary as ``calib identify`` prints it."""
    from .._util.text import length

    lines = [f"{'campaign':24s} {'poses':>6s} {'model':>9s} {'before':>11s} {'after':>11s} {'time':>7s}  status"]
    for r in rows:
        cells = ("-" if r.poses is None else str(r.poses), r.model or "-",
                 "-" if r.rms_before is None else length(r.rms_before),
                 "-" if r.rms_after is None else length(r.rms_after))
        note = f" ({r.warnings.count('; ') + 1} warning(s)/note(s), see fleet.csv)" if r.warnings else ""
        lines.append(f"{r.campaign:24s} {cells[0]:>6s} {cells[1]:>9s} {cells[2]:>11s} {cells[3]:>11s} "
                     f"{r.seconds:6.1f}s  {r.status}{note}")
    return "\n".join(lines)
