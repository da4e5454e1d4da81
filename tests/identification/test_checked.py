"""The checked pipeline ``calib identify`` runs (calib.identification.checked): campaigns that cannot
identify the robot, results that do not explain their data or may be wrong (beyond manufacturing
tolerances, the wrong robot, orientation conventions), solver failures, and refusals that name their
likely cause (docs/bad-input.md).
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from conftest import PANDA_SOCKETS, SCARA, SCARA_TEXT, identify_refused, measure, refused, save_npz

import calib
import calib._util.files
from calib.cli.entry import main

TURNTABLE = """<?xml version="1.0"?>
<robot name="turntable"><link name="base"/><link name="plate"/><link name="tip"/>
<joint name="table" type="revolute"><parent link="base"/><child link="plate"/><origin xyz="0 0 0.2"/>
<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="tip_joint" type="fixed"><parent link="plate"/><child link="tip"/><origin xyz="0.3 0.05 0.02"/></joint>
</robot>
"""


LASER = calib.robot.ROBOTS_DIR.parent / "data" / "ur10-laser-tracker" / "measurements_grid.csv"


TRACKER_COLUMNS = {"x": "measurement_x", "y": "measurement_y", "z": "measurement_z", "rx": "measurement_rx",
                   "ry": "measurement_ry", "rz": "measurement_rz"}


@pytest.fixture(scope="module")
def ur10_tracker():
    return calib.load_robot(robot="ur10", tool="tool0")


@pytest.fixture(scope="module")
def gross_outlier(ur5):
    meas = calib.simulate(ur5, 40, noise=20e-6, seed=3)
    p = meas.position.copy()
    p[7] += [0.3, 0.2, 0.1]
    return calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=p)


def test_fewer_poses_than_parameters(tmp_path, capsys, truth):
    meas = truth[0]
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q[:4], meas.position[:4]),
                      "4 poses give 12 measured values", "parameters", "measure")


def test_degenerate_campaign_names_what_is_unseen(tmp_path, capsys, scara_robot, truth):
    """Only joint 2 moves: no joint parameter is determined; the message lists what is not."""
    meas, ev = truth
    q = meas.q.copy()
    q[:, 0], q[:, 2] = 0.3, -0.1
    pos = measure(scara_robot, ev, q)
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, pos), "determine no joint parameter",
                      "not determined: ", "joint2.tx", "move every joint")


def test_collinear_campaign(tmp_path, capsys, scara_robot, truth):
    """Only the quill moves: the points are on a line."""
    meas, ev = truth
    q = meas.q.copy()
    q[:, 0], q[:, 1] = 0.3, 0.2
    pos = measure(scara_robot, ev, q)
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, pos), "collinear")


def test_rank_deficient_campaign_notes_unseen_parameters(tmp_path, capsys):
    """The seed's planar grid (quill never moves): identified, with a note naming what it cannot see."""
    data, out = tmp_path / "m.npz", tmp_path / "out"
    assert main(["simulate", "--robot", "scara", "--errors", "seed", "--grid", "6x6x1", "--out", str(data)]) == 0
    capsys.readouterr()
    assert main(["identify", "--robot", "scara", "--data", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("note: these poses do not determine") and "joint3.rx" in err


def test_two_metre_wrong_linkrefused(tmp_path, capsys):
    """Measurements of a SCARA whose first link is 2.45 m, identified with the 0.45 m URDF."""
    wrong = tmp_path / "wrong.urdf"
    wrong.write_text(SCARA_TEXT.replace('<origin xyz="0.45 0 0"', '<origin xyz="2.45 0 0"'))
    data = tmp_path / "m.npz"
    assert main(["simulate", "--urdf", str(wrong), "--poses", "40", "--out", str(data)]) == 0
    capsys.readouterr()
    err = identify_refused(capsys, tmp_path, lambda p: p.write_bytes(data.read_bytes()))
    assert any(s in err for s in ("beyond sane bounds", "did not converge", "still misses the data")), err


def test_inconsistent_data_not_exported(tmp_path, capsys, truth):
    """One pose's joint 1 value off by 0.5 rad: the fit cannot explain it; it is not exported."""
    meas = truth[0]
    pos = meas.position
    q = meas.q.copy()
    q[0, 0] += 0.5
    identify_refused(capsys, tmp_path, lambda p: save_npz(p, q, pos), "still misses the data", "mm RMS")


@pytest.mark.parametrize(
    "case, needle",
    [("nan", "non-finite"), ("raises", "solver failed"),
     ("joint_far", ("beyond sane bounds", "still misses the data"))],
)
def test_solver_failures_never_export(case, needle, tmp_path, capsys, monkeypatch, truth):
    import calib.identification.gauss_newton as gn

    def fake(fun_jac, n, scale, **kw):
        if case == "raises":
            raise np.linalg.LinAlgError("SVD did not converge")
        y = np.full(n, np.nan if case == "nan" else (0.5 if case == "joint_far" else 0.0))
        return gn.Solution(y, 0.0 if case != "nan" else np.nan, 1, 1, "fake", n)

    monkeypatch.setattr(gn, "solve", fake)
    meas = truth[0]
    err = identify_refused(capsys, tmp_path, lambda p: save_npz(p, meas.q, meas.position))
    assert any(n in err for n in ((needle,) if isinstance(needle, str) else needle)), err


def test_budget_spent_is_a_warning_not_a_refusal(tmp_path, capsys, monkeypatch, truth):
    """A fit still improving when its evaluation budget is spent keeps its best point, exports, and
    says so in one warning line, kept in result.json (issue 17: never "the maximum number of
    function evaluations is exceeded" for legitimate data)."""
    import calib.identification.solver

    monkeypatch.setattr(calib.identification.solver, "MAX_NFEV", 2)
    meas = truth[0]
    data, out = tmp_path / "data.npz", tmp_path / "out"
    save_npz(data, meas.q, meas.position)
    assert main(["identify", "--urdf", str(SCARA), "--data", str(data), "--out", str(out), "--model", "full"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: the final fit was still improving") == 1 and "Traceback" not in err
    result = json.loads((out / "result.json").read_text())
    assert any(w.startswith("the final fit was still improving") for w in result["warnings"])
    assert result["solver_status"] == 0 and not result["solver_success"]


def test_one_joint_robot_end_to_end_and_noise_relative_tolerance(tmp_path, capsys):
    """A turntable crashed simulate (IndexError); identify then refused it ('no joint parameter');
    compensate printed '0 converged (max residual 0 m)' and judged against 1e-10 m."""
    urdf, data, cal = tmp_path / "t.urdf", tmp_path / "m.npz", tmp_path / "cal"
    urdf.write_text(TURNTABLE)
    assert main(["simulate", "--urdf", str(urdf), "--poses", "30", "--noise", "1e-5", "--seed", "2",
                 "--out", str(data)]) == 0
    assert main(["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(cal), "--model", "full"]) == 0
    out, err = capsys.readouterr()
    assert "note: no campaign of this chain determines a joint parameter" in err and "Traceback" not in err
    c = calib.load_calibration(cal)
    assert 5e-6 < c.result.noise_estimate < 2e-5 and c.result.rms_after < 2e-5
    # targets the calibrated turntable reaches up to 2 um (less than its noise): reached
    qv = np.linspace(-2, 2, 6)[:, None]
    p = c.positions(["table"], qv) + np.array([0.0, 0.0, 2e-6])
    targets = tmp_path / "t.npz"
    np.savez(targets, position=p)
    assert main(["compensate", "--calibration", str(cal), "--targets", str(targets), "--out",
                 str(tmp_path / "c.npz")]) == 0
    out = capsys.readouterr().out
    assert "the calibration's noise estimate" in out and "6 converged" in out and "all reached" in out
    assert main(["compensate", "--calibration", str(cal), "--targets", str(targets), "--tol", "1e-10", "--out",
                 str(tmp_path / "c2.npz")]) == 0
    out = capsys.readouterr().out
    assert "none converged" in out and "max residual 0 m" not in out and "largest miss 1.9" in out
    assert main(["report", "--calibration", str(cal), "--data", str(data), "--out", str(tmp_path / "r")]) == 0


def test_point_on_the_joint_axis_asks_for_the_tool_offset(tmp_path, capsys):
    """A turntable whose tool link origin is on its axis: the nominal point does not move, so the
    instrument cannot be registered from it; the refusal says to give --tool-offset, which works."""
    urdf = tmp_path / "t.urdf"
    urdf.write_text('<robot name="t"><link name="b"/><link name="p"/><joint name="j" type="revolute"><parent link="b"/>'
                    '<child link="p"/><origin xyz="0.3 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" '
                    'effort="1" velocity="1"/></joint></robot>')
    data = tmp_path / "t.npz"
    assert main(["simulate", "--urdf", str(urdf), "--poses", "20", "--noise", "1e-5", "--out", str(data)]) == 0
    capsys.readouterr()
    refused(capsys, ["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(tmp_path / "o")],
            "--tool-offset")
    assert not (tmp_path / "o").exists()
    assert main(["identify", "--urdf", str(urdf), "--data", str(data), "--out", str(tmp_path / "o"),
                 "--tool-offset", "0.05,0,0.02"]) == 0
    assert json.loads((tmp_path / "o" / "result.json").read_text())["rms_after"] < 1e-4


@pytest.mark.parametrize("wrong", [{"euler": "xyz"}, {"angles": "rad"}])
def test_orientation_read_in_the_wrong_convention_is_refused(wrong, ur10_tracker):
    opts = {"units": "mm", "angles": "deg", "joint_angles": "rad", "euler": "XYZ", "columns": TRACKER_COLUMNS,
            **wrong}
    meas = calib.load_measurements(LASER, robot=ur10_tracker, **opts).subset(np.arange(0, 600, 15))
    with pytest.raises(calib.IdentificationError, match="orientation residuals are .* mrad RMS .* Euler order"):
        calib.identification.checked.identify_checked(ur10_tracker, meas, model="base-tool")


def test_a_quaternion_written_w_first_warns(tmp_path, ur10_tracker):

    opts = {"units": "mm", "angles": "deg", "joint_angles": "rad", "euler": "XYZ", "columns": TRACKER_COLUMNS}
    meas = calib.load_measurements(LASER, robot=ur10_tracker, **opts).subset(np.arange(0, 600, 15))
    rows = [",".join([*meas.joint_names, "x", "y", "z", "qx", "qy", "qz", "qw"])]
    for q, T in zip(meas.q, meas.pose, strict=True):
        qu = pin.Quaternion(T[:3, :3].copy())
        rows.append(",".join(repr(float(v)) for v in [*q, *T[:3, 3], qu.w, qu.x, qu.y, qu.z]))  # w first
    (tmp_path / "w.csv").write_text("\n".join(rows) + "\n")
    result = calib.identification.checked.identify_checked(ur10_tracker, calib.load_measurements(tmp_path / "w.csv",
                                                                                    robot=ur10_tracker))
    assert any("wrist_3_joint" in w and "quaternion written w first" in w for w in result.warnings), result.warnings


def test_identified_as_the_wrong_robot_warns(ur5):
    meas = calib.simulate(ur5, 60, noise=20e-6, seed=1)
    result = calib.identification.checked.identify_checked(calib.load_robot(robot="ur10"), meas, model="full")
    warned = [w for w in result.warnings if "beyond manufacturing tolerances" in w]
    assert len(warned) == 1 and "elbow_joint 187" in warned[0], result.warnings


def test_a_robust_fit_is_judged_robustly(ur5, gross_outlier):
    result = calib.identification.checked.identify_checked(ur5, gross_outlier, loss="soft_l1", model="full")
    assert any("judged by the median pose" in w and "--drop-outliers" in w for w in result.warnings), result.warnings
    with pytest.raises(calib.IdentificationError, match=r"1 outlier pose\(s\) .*7\) may pull the whole fit: "
                                                        "--drop-outliers"):
        calib.identification.checked.identify_checked(ur5, gross_outlier, model="full")


def test_refusals_name_the_likely_cause(tmp_path, ur5, monkeypatch):
    meas = calib.simulate(ur5, 40, noise=20e-6, seed=3)
    q = meas.q.copy()
    q[:, 4] *= -1
    flipped = calib.Measurements(q=q, joint_names=meas.joint_names, position=meas.position)
    far = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.position + [2.0, 0, 0])
    with pytest.raises(calib.DataError, match="with --fix-base .* in the instrument's frame; leave out --fix-base"):
        calib.identification.checked.identify_checked(ur5, far, fix_base=True)
    from calib.identification.diagnosis import likely_causes

    # on the error line of a refusal (here the solver's "did not converge"), as identify_checked puts it
    assert any("with joint 'wrist_2_joint' negated the nominal model fits" in c for c in likely_causes(ur5, flipped))
    from calib.exceptions import IdentificationError

    def refuse(*a, **k):
        raise IdentificationError("the solver did not converge")

    monkeypatch.setattr(calib.IdentificationProblem, "solve", refuse)
    with pytest.raises(IdentificationError, match=r"did not converge \(with joint 'wrist_2_joint' negated"):
        calib.identification.checked.identify_checked(ur5, flipped, model="full")

    tiny = calib.Measurements(q=np.deg2rad(meas.q), joint_names=meas.joint_names, position=meas.position)
    assert any("radians read as degrees" in c for c in likely_causes(ur5, tiny))
    assert not any("radians read as degrees" in c or "negated" in c for c in likely_causes(ur5, meas))
    single = calib.Measurements(q=meas.q, joint_names=meas.joint_names, point_id=np.zeros(40, int))
    assert any("single socket" in c for c in likely_causes(ur5, single))
    from calib.data.sockets import load_sockets

    panda = calib.load_robot(PANDA_SOCKETS / "panda.urdf", tool="ball_link")
    socks = load_sockets(PANDA_SOCKETS, panda.chain_names)
    assert not likely_causes(panda, socks)
    ids = socks.point_id.copy()
    ids[ids == 2] = 0  # placement 2's first socket given placement 1's id
    reused = calib.Measurements(q=socks.q, joint_names=socks.joint_names, point_id=ids)
    assert any("point id 0's configurations" in c and "reused across placements" in c
               for c in likely_causes(panda, reused))
