"""A calibration used on other days, and within one small session, judged side by side (issue 25).

Across days (the calibration fitted on one session, scored on others, no re-registration: each data
set's instrument frame is fixed between its sessions):

- ``tiago``: FIGAROH's TIAGo mocap sessions (``data/tiago-mocap``), each of the four as training, the
  three others held out; marker 1 (FIGAROH's), and the four markers the file holds (scored on marker 1);
  FIGAROH 1.0.2 ``full_params`` beside it where installed (``pip install -e ".[bench]"``), run as
  ``benchmarks/vs_figaroh.py`` runs it;
- ``tracker``: the laser-tracker series A split by day (its ``Timestamp`` column read as the day,
  ``--column day=Timestamp``): fitted on 14-16 July 2020 (8 129 rows), scored on 17-18 July (3 782 rows),
  position rows; the default leaving each of the three fitted days out beside the default on the same
  poses without their days (generalised cross-validation, as before days were read);
- ``tiago-days``: the same four TIAGo sessions as days of one mocap frame (they share it): each held out in
  turn, the three others fitted together with their session as the day (the default leaving each of the
  three out) beside the same poses without days (generalised cross-validation);
- ``markers``: the same TIAGo sessions, the four markers of the hand's rigid body against one (issue 25's
  "with four markers at least as good as with marker 1"): the four-marker calibration held out at marker 1
  beside the marker-1 calibration (the goal as written), and at all four markers beside the four
  single-marker calibrations, each held out at its own marker (the like-for-like comparison for a
  calibration whose job is the rigid body: the same held-out poses and points); with ``--oracle`` also the
  best geometric candidate in hindsight (the complete model with each prior of the choice's grid, fitted on
  the session, held out at marker 1) for one marker and for four: what no choice of prior can beat;
- ``camera``: the UR10 camera pose data in FIGAROH's 5 folds (``benchmarks/vs_figaroh.py``), position
  and rotation; with ``--oracle`` also the candidate chosen on each fold and every candidate of the choice
  held fixed on all five folds (position, rotation and the whitened pose error the choice compares).

Within one small session, beside them (the same rule judged on both): ``benchmarks/realdata.py``'s
16-pose splits (position and pose data) and ``benchmarks/narrow.py``'s TALOS campaigns.

For every case: the default (``calib identify``'s settings), ``--model full`` and ``--terms none`` (the
default without joint-space terms), held-out RMS [mm] (and [mrad]); ``urdf+T``: ``calibrated.urdf`` with
``result.json``'s ``instrument_T_base`` (what a ROS user publishes) against the ``--terms none``
calibration's (goal: within 5 %).

    python benchmarks/across_days.py [--cases tiago,tiago-days,markers,tracker,camera,small] [--no-figaroh]
        [--tracker-rows K] [--sessions K] [--oracle]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import calib
from calib.exceptions import CalibWarning
from calib.identification.selection.choice import PRIORS
from calib.model.so3 import rotation_errors

sys.path.insert(0, str(Path(__file__).resolve().parent))
import narrow  # noqa: E402
import realdata  # noqa: E402
from laser_tracker import COLUMNS, DATA  # noqa: E402
from scenarios import TIAGO_JOINTS, tiago_sessions  # noqa: E402

#: FIGAROH 1.0.2 full_params on the TIAGo sessions (each as training, marker 1), measured with
#: benchmarks/vs_figaroh.py's driver; the goals are 1.05 x each and the mean
FIGAROH_TIAGO = {"11-30 15:44": 2.80, "11-26": 2.33, "11-30 14:03": 2.15, "11-30 15:04": 3.24}
FIGAROH_CAMERA = (3.98, 7.06)  # [mm], [mrad]
#: the days series A is fitted on (the file's Timestamp column: 20200714163904 ...); the others are held out
TRACKER_FITTED = ("2020-07-14", "2020-07-15", "2020-07-16")


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def held_out(robot, result, test, terms: bool = True) -> tuple[float, float | None]:
    """Held-out RMS of the 3-D error [m] (and for pose data of the rotation angle [rad]) of a
    calibration, with its terms (``Calibration.measure``) or calibrated.urdf + instrument_T_base alone."""
    p, R = calib.Calibration.of(robot, result).measure(test.joint_names, test.q, terms=terms)
    pos = _rms(np.linalg.norm(p[:, 0] - test.points, axis=1))
    if R is None or test.pose is None:
        return pos, None
    return pos, _rms(np.linalg.norm(rotation_errors(R, test.pose[:, :3, :3]), axis=1))


def fit_all(robot, train) -> dict[str, calib.CalibrationResult]:
    return {"default": calib.identify(robot, train, model="auto"),
            "full": calib.identify(robot, train, model="full"),
            "terms none": calib.identify(robot, train, model="auto", terms="none")}


def chosen(result) -> str:
    sel = result.model_selection or {}
    return (result.model + (f" {result.prior:g}" if result.model == "full" else "")
            + "".join(f" +{t}" for t in sel.get("terms", [])))


def tiago(tmp: Path, figaroh: bool) -> None:
    print("TIAGo mocap, each session fitted, the three others held out (no re-registration), held-out RMS [mm]")
    robot, one = tiago_sessions(tmp, markers=1)
    _, four = tiago_sessions(tmp, markers=4)
    fig = _figaroh_tiago(tmp, one) if figaroh else {}
    rows = []
    print(f"  {'training session':16s} {'default m1':>11s} {'full m1':>8s} {'4 markers':>10s} {'FIGAROH':>8s} "
          f"{'goal':>6s} {'urdf+T':>7s} {'terms none':>10s}  chosen (marker 1 | 4 markers)")
    for label in one:
        test = [m for k, m in one.items() if k != label]
        test = calib.Measurements(q=np.vstack([m.q for m in test]), joint_names=test[0].joint_names,
                                  position=np.vstack([m.points for m in test]))
        r = fit_all(robot, one[label])
        r4 = calib.identify(robot, four[label], model="auto")
        d, f, m4 = (held_out(robot, x, test)[0] for x in (r["default"], r["full"], r4))
        urdf, none = held_out(robot, r["default"], test, terms=False)[0], held_out(robot, r["terms none"], test)[0]
        figure = fig.get(label, FIGAROH_TIAGO[label] / 1e3)
        rows.append((d, m4, figure))
        print(f"  {label:16s} {1e3 * d:11.2f} {1e3 * f:8.2f} {1e3 * m4:10.2f} {1e3 * figure:8.2f} "
              f"{1.05 * FIGAROH_TIAGO[label]:6.2f} {1e3 * urdf:7.2f} {1e3 * none:10.2f}  {chosen(r['default'])} | "
              f"{chosen(r4)}")
    d, m4, fg = (np.mean([x[k] for x in rows]) for k in range(3))
    goal = np.mean(list(FIGAROH_TIAGO.values()))
    print(f"  {'mean':16s} {1e3 * d:11.2f} {'':8s} {1e3 * m4:10.2f} {1e3 * fg:8.2f} {goal:6.2f}   (goals: every "
          f"session <= 1.05 x FIGAROH, the mean <= {goal:.2f} mm, 4 markers at least as good as marker 1)")
    print(f"  ({'FIGAROH run here' if fig else 'FIGAROH figures measured with benchmarks/vs_figaroh.py'})")


def tiago_days(tmp: Path) -> None:
    """Each TIAGo session held out, the three others fitted as days of the one mocap frame (marker 1)."""
    robot, one = tiago_sessions(tmp, markers=1)
    print("\nTIAGo mocap, each session held out, the three others fitted together as days of the one mocap frame "
          "(marker 1); held-out RMS [mm], and the held-out RMS the choice scored its chosen candidate by")
    print(f"  {'held-out session':16s} {'days':>7s} {'scored':>7s} {'GCV':>7s} {'scored':>7s}  chosen (days | GCV)")
    out = []
    for label, test in one.items():
        train = [m for k, m in one.items() if k != label]
        day = np.concatenate([[k] * len(m) for k, m in one.items() if k != label])
        q, p = np.vstack([m.q for m in train]), np.vstack([m.points for m in train])
        r = [calib.identify(robot, calib.Measurements(q=q, joint_names=test.joint_names, position=p, day=d),
                            model="auto") for d in (day, None)]
        e = [held_out(robot, x, test)[0] for x in r]
        out.append(e)
        print(f"  {label:16s} {1e3 * e[0]:7.3f} {1e3 * _scored(r[0]):7.3f} {1e3 * e[1]:7.3f} {1e3 * _scored(r[1]):7.3f}"
              f"  {chosen(r[0])} | {chosen(r[1])}")
    print(f"  {'mean':16s} {1e3 * np.mean([e[0] for e in out]):7.3f} {'':7s} {1e3 * np.mean([e[1] for e in out]):7.3f}")


def markers(tmp: Path, oracle: bool = False, sessions: int | None = None) -> None:
    """The four markers of the hand's rigid body against one, each TIAGo session fitted and the three
    others held out (module docstring); ``sessions``: the first ``sessions`` training sessions only."""
    robot, four = tiago_sessions(tmp, markers=4)
    print("\nTIAGo mocap, four markers of the hand's rigid body against one (each session fitted, the three others "
          "held out), held-out RMS [mm]: at marker 1, the marker-1 and the four-marker default; at all four "
          "markers, each marker's own single-marker default (pooled over the four) and the four-marker default")
    head = (f"  {'training session':16s} {'m1: 1 marker':>12s} {'4 markers':>10s}  {'all: 1 each':>11s} "
            f"{'4 markers':>10s}")
    print(head + ("  oracle at m1: 1 marker | 4 markers (prior)" if oracle else ""))
    rows = []
    for label in list(four)[:sessions]:
        held = [m for k, m in four.items() if k != label]
        points = np.concatenate([m.markers for m in held])
        test = calib.Measurements(q=np.vstack([m.q for m in held]), joint_names=held[0].joint_names, position=points)
        train = four[label]
        single = [calib.Measurements(q=train.q, joint_names=train.joint_names, position=train.markers[:, k])
                  for k in range(4)]
        each = [_marker_errors(robot, calib.identify(robot, m, model="auto"), test)[:, k] for k, m in enumerate(single)]
        e4 = _marker_errors(robot, calib.identify(robot, train, model="auto"), test)
        row = (_rms(each[0]), _rms(e4[:, 0]), _rms(np.stack(each, axis=1)), _rms(e4))
        rows.append(row)
        line = f"  {label:16s} {1e3 * row[0]:12.2f} {1e3 * row[1]:10.2f}  {1e3 * row[2]:11.2f} {1e3 * row[3]:10.2f}"
        if oracle:
            best = [min((_rms(_marker_errors(robot, calib.identify(robot, m, model="full", prior=p, terms="none"),
                                             test)[:, 0]), p) for p in PRIORS) for m in (single[0], train)]
            line += "  " + " | ".join(f"{1e3 * e:.2f} ({p:g})" for e, p in best)
        print(line)
    mean = [1e3 * np.mean([r[k] for r in rows]) for k in range(4)]
    print(f"  {'mean':16s} {mean[0]:12.2f} {mean[1]:10.2f}  {mean[2]:11.2f} {mean[3]:10.2f}")


def _marker_errors(robot, result, test) -> np.ndarray:
    """N x K held-out 3-D errors [m] of each marker of ``test`` (position N x K x 3) predicted by a
    calibration of the same K markers, or of one (K = 1: its point against each marker's column)."""
    p = calib.Calibration.of(robot, result).measure(test.joint_names, test.q)[0]
    return np.linalg.norm(p - test.position.reshape(len(test), -1, 3), axis=-1)


def _figaroh_tiago(tmp: Path, sessions: dict) -> dict[str, float]:
    """FIGAROH full_params on each TIAGo session (marker 1), held out on the three others [m]."""
    import vs_figaroh  # imports FIGAROH (seconds): only when it runs

    if vs_figaroh.FIGAROH_ERROR:
        print(f"  FIGAROH: {vs_figaroh.FIGAROH_ERROR}")
        return {}
    import pinocchio as pin

    urdf = vs_figaroh.tiago_urdf(tmp)
    model = pin.buildModelFromUrdf(str(urdf))
    out = {}
    cols = ["x1", "y1", "z1", *TIAGO_JOINTS]
    for label, meas in sessions.items():
        rows = [[repr(float(v)) for v in (*meas.points[i], *meas.q[i])] for i in range(len(meas))]
        path = vs_figaroh._write_rows(tmp / f"tiago_{len(out)}.csv", cols, rows)
        others = [m for k, m in sessions.items() if k != label]
        held = vs_figaroh.Poses(list(meas.joint_names), np.vstack([m.q for m in others]),
                                np.vstack([m.points for m in others]))
        fold = vs_figaroh.Fold(label, path, vs_figaroh.Poses(list(meas.joint_names), meas.q, meas.points), held)
        case = vs_figaroh.Case("tiago-mocap", label, "example", urdf, "wrist_ft_tool_link", "arm_7_joint", False, 0.05,
                               ("full_params",), [fold], path)
        config = vs_figaroh.figaroh_config(case, path, "full_params", tmp / f"tiago_{len(out)}.yaml")
        seconds, cal = vs_figaroh.figaroh_fit(case, fold, "full_params", config, model)
        out[label] = _rms(vs_figaroh.figaroh_score(case, fold, cal, model, seconds).held_out)
    return out


def tracker(rows: int | None = None, oracle: bool = False) -> None:
    """Series A by day, read as the file is (``--column day=Timestamp``: each stamp's calendar date): the default
    leaving each of the three fitted days out (the file's days), beside the default as before (the same poses
    without their days: generalised cross-validation). ``rows``: every ``rows``-th row of the file only (a quick
    run); ``oracle``: also the complete model with each prior and each set of terms, scored on the held-out days
    (what the best choice could have been)."""
    robot = calib.load_robot(robot="ur10", tool="tool0")
    m = calib.load_measurements(DATA, robot=robot, units="mm", angles="deg", joint_angles="rad", euler="XYZ",
                                columns={**COLUMNS, "day": "Timestamp"})
    m = calib.Measurements(q=m.q, joint_names=m.joint_names, position=m.points, day=m.day)  # position rows
    if rows:
        m = m.subset(np.arange(0, len(m), rows))
    fitted = np.isin(m.day, TRACKER_FITTED)
    train, test = m.subset(fitted), m.subset(~fitted)
    plain = calib.Measurements(q=train.q, joint_names=train.joint_names, position=train.position)
    seconds = {"default, days": [], "default (GCV)": []}
    for _ in range(3):  # the default's time, leaving days out and as before, interleaved
        for name, data in (("default, days", train), ("default (GCV)", plain)):
            t = time.perf_counter()
            res = calib.identify(robot, data, model="auto")
            seconds[name].append(time.perf_counter() - t)
    r = {"default": res, "full": calib.identify(robot, plain, model="full"),
         "terms none": calib.identify(robot, plain, model="auto", terms="none")}
    by_day = {"default, days": calib.identify(robot, train, model="auto"),
              "terms none, days": calib.identify(robot, train, model="auto", terms="none")}
    bt = calib.identify(robot, plain, model="base-tool")
    print(f"\nlaser tracker series A by day: fitted {', '.join(TRACKER_FITTED)} ({len(train)} rows), held out the "
          f"other days ({len(test)}), the same tracker frame; held-out RMS [mm], and the held-out RMS the choice "
          "scored its chosen candidate by; the default's fit took " + ", ".join(
              f"{min(v):.2f}-{max(v):.2f} s {k.split(', ')[-1]}" for k, v in seconds.items()) + " (3 runs each)")
    print(f"  {'':18s} {'held out':>9s} {'scored':>8s}  chosen, scored by")
    for name, res in [("default (GCV)", r["default"]), *by_day.items(), ("full", r["full"]),
                      ("terms none (GCV)", r["terms none"]), ("base-tool", bt)]:
        sel = res.model_selection
        score = "" if not sel else f"{1e3 * _scored(res):8.4f}"
        how = "" if not sel else f", {sel['scoring']}"
        print(f"  {name:18s} {1e3 * held_out(robot, res, test)[0]:9.4f} {score:>8s}  ({chosen(res)}{how})")
    urdf = held_out(robot, r["default"], test, terms=False)[0]
    print(f"  {'urdf+T':18s} {1e3 * urdf:9.4f} {'':8s}  (calibrated.urdf + instrument_T_base of the default (GCV))")
    if oracle:
        print("  the oracle's candidates: the complete model with each prior and terms, fitted on the fitted days, "
              "held out [mm]")
        for terms in ("none", "compliance", "harmonics", "compliance,harmonics"):
            with warnings.catch_warnings():  # a few held-out poses beyond the fitted days' joint values, each fit
                warnings.simplefilter("ignore", CalibWarning)
                e = [held_out(robot, calib.identify(robot, plain, model="full", prior=p, terms=terms), test)[0]
                     for p in (0.0, 1.0, 10.0, 100.0)]
            print(f"    {terms:22s} " + "  ".join(f"prior {p:g}: {1e3 * v:.4f}" for p, v in zip((0, 1, 10, 100), e,
                                                                                              strict=True)))


def _scored(result) -> float:
    """The held-out RMS [m] the model choice measured for the candidate it chose."""
    sel = result.model_selection
    return next(c["cv_position_rms"] for c in sel["candidates"]
                if (c["model"], c["prior"], list(c.get("terms", ()))) == (sel["model"], sel["prior"], sel["terms"]))


def camera(folds: int = 5, oracle: bool = False) -> None:
    """The UR10 camera pose data in FIGAROH's 5 folds (the first ``folds`` of them); with ``oracle``, the
    candidate chosen on each fold and every candidate of the choice held fixed on all of them."""
    robot, meas = realdata.load("pose")
    parts = np.array_split(np.random.default_rng(0).permutation(len(meas)), 5)
    e = {k: ([], []) for k in ("default", "full", "terms none", "urdf+T")}
    fixed: dict[tuple, list] = {}  # per candidate, per fold (squared errors summed: position, rotation, whitened)
    lines = []  # per fold, what it chose and the candidate best held out
    n = sum(len(p) for p in parts[:folds])
    for i, held in enumerate(parts[:folds]):
        train = meas.subset(np.sort(np.concatenate([p for k, p in enumerate(parts) if k != i])))
        test = meas.subset(np.sort(held))
        r = fit_all(robot, train)
        for name, res in r.items():
            pos, rot = held_out(robot, res, test)
            e[name][0].append(pos * np.sqrt(len(test)))
            e[name][1].append(rot * np.sqrt(len(test)))
        pos, rot = held_out(robot, r["default"], test, terms=False)
        e["urdf+T"][0].append(pos * np.sqrt(len(test)))
        e["urdf+T"][1].append(rot * np.sqrt(len(test)))
        if oracle:
            lines.append(_camera_fold(robot, train, test, r["default"], i, fixed))
    print(f"\nUR10 camera pose data, FIGAROH's 5 folds{'' if folds == 5 else f' (the first {folds})'}, pooled held-out "
          f"RMS (goal <= {FIGAROH_CAMERA[0]} mm and <= {FIGAROH_CAMERA[1]} mrad, FIGAROH full_params)")
    for name, (pos, rot) in e.items():
        print(f"  {name:12s} {1e3 * np.sqrt(np.sum(np.square(pos)) / n):.3f} mm  "
              f"{1e3 * np.sqrt(np.sum(np.square(rot)) / n):.3f} mrad")
    if oracle:
        print("\n".join(lines))
        print("  every candidate held fixed on every fold (fitted on each fold's training poses), pooled held-out RMS: "
              "position [mm], rotation [mrad], whitened pose error [mm] (rotation weighed by each fold's default "
              "fit's position / angular noise, as the choice weighs it)")
        for (model, prior), v in fixed.items():
            tot = np.sum(v, axis=0) / n
            print(f"    {model:9s} {prior:<7g} {1e3 * np.sqrt(tot[0]):7.3f} {1e3 * np.sqrt(tot[1]):7.3f} "
                  f"{1e3 * np.sqrt(tot[2]):7.3f}")


def _camera_fold(robot, train, test, default, i: int, fixed: dict) -> str:
    """One camera fold's candidates for ``camera(oracle=True)``: each of the default's geometric candidates fitted
    on ``train`` and held out on ``test`` (squared errors summed into ``fixed``); returns what the fold chose, and
    the candidate whose whitened held-out error is least, in words."""
    w = default.noise_estimate / default.angular_noise_estimate  # [m/rad], the choice's rotation weight
    best = None
    for c in default.model_selection["candidates"]:
        if c.get("terms"):
            continue
        res = calib.identify(robot, train, model=c["model"], prior=c["prior"], terms="none")
        pos, rot = held_out(robot, res, test)
        sq = len(test) * np.array([pos**2, rot**2, pos**2 + (w * rot) ** 2])
        fixed.setdefault((c["model"], c["prior"]), []).append(sq)
        if best is None or sq[2] < best[0][2]:
            best = (sq, c)
    return (f"  fold {i}: chose {chosen(default)} (rotation weight {w:.3f} m/rad); least whitened held-out error: "
            f"{best[1]['model']} {best[1]['prior']:g} ({1e3 * np.sqrt(best[0][0] / len(test)):.3f} mm, "
            f"{1e3 * np.sqrt(best[0][1] / len(test)):.3f} mrad)")


def small() -> None:
    print("\nwithin one small session (benchmarks/realdata.py's 20 splits of 16 poses; benchmarks/narrow.py), "
          "held-out RMS [mm], mean over splits")
    for kind in ("position", "pose"):
        robot, meas = realdata.load(kind)
        rng = np.random.default_rng(0)
        auto, rot = [], []
        for _ in range(20):
            perm = rng.permutation(len(meas))
            out = realdata.split_errors(robot, meas, np.sort(perm[:16]), np.sort(perm[16:]))
            auto.append(out["auto"][0])
            rot.append(out["auto"][1])
        extra = "" if rot[0] is None else f", orientation {1e3 * _rms(rot):.3f} mrad"
        se = 1e3 * np.std(auto) / np.sqrt(20)
        print(f"  realdata {kind:8s} default {1e3 * np.mean(auto):.3f} +- {se:.3f}{extra}")
    d = [narrow.run_seed(s)["default"] for s in range(5)]
    print(f"  narrow TALOS      default {1e3 * np.mean(d):.3f} (5 seeds: {' '.join(f'{1e3 * v:.3f}' for v in d)})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="tiago,tiago-days,markers,tracker,camera,small")
    ap.add_argument("--no-figaroh", action="store_true", help="use FIGAROH's measured TIAGo figures, do not run it")
    ap.add_argument("--folds", type=int, default=5, help="camera: the first FOLDS of FIGAROH's 5 folds")
    ap.add_argument("--tracker-rows", type=int, default=None, help="tracker: every K-th row of the file only")
    ap.add_argument("--sessions", type=int, default=None, help="markers: the first K training sessions only")
    ap.add_argument("--oracle", action="store_true",
                    help="tracker, markers, camera: also the candidates held out (what the best choice could be)")
    args = ap.parse_args(argv)
    cases = set(args.cases.split(","))
    with tempfile.TemporaryDirectory() as d:
        if "tiago" in cases:
            tiago(Path(d), not args.no_figaroh)
        if "tiago-days" in cases:
            tiago_days(Path(d))
        if "markers" in cases:
            markers(Path(d), args.oracle, args.sessions)
    if "tracker" in cases:
        tracker(args.tracker_rows, args.oracle)
    if "camera" in cases:
        camera(args.folds, args.oracle)
    if "small" in cases:
        small()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
