"""Campaigns that the benchmarks and the tests share: simulated reproductions of real ones, whose
truth is known, and FIGAROH's real TIAGo sessions (``data/tiago-mocap``) on their robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import calib
from calib.robot import known_robots

DATA = Path(__file__).resolve().parents[1] / "data"
TIAGO_JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
TIAGO_TRAIN = "qualisys_2021-11-30_static_postures.csv"
#: FIGAROH's held-out sessions: validation, then its two confirmation sessions
TIAGO_HELD_OUT = {"11-26": "qualisys_2021-11-26_static_postures.csv",
                  "11-30 14:03": "qualisys_2021-11-30-1403_static_postures.csv",
                  "11-30 15:04": "qualisys_2021-11-30-1504_static_postures.csv"}
#: the four sessions, by label, in time order of FIGAROH's protocol (training first)
TIAGO_SESSIONS = {"11-30 15:44": TIAGO_TRAIN, **TIAGO_HELD_OUT}
#: where example-robot-data's tiago_no_hand.urdf differs from FIGAROH's tiago_48_schunk.urdf on the chain
TIAGO_48_ORIGINS = (('xyz="0.125 0.0165 -0.031"', 'xyz="0.125 0.0195 -0.031"'),  # arm_2_joint
                    ('xyz="0.0895 0.0 0.0015"', 'xyz="0.0895 0.0 -0.0015"'))  # arm_3_joint


def tiago_urdf(tmp: Path) -> Path:
    """example-robot-data's tiago_no_hand.urdf with the chain of FIGAROH's tiago_48_schunk.urdf, written
    into the folder ``tmp`` (that URDF's licence does not allow copying it: data/tiago-mocap/README.md)."""
    text = known_robots()["tiago_no_hand"].read_text()
    for old, new in TIAGO_48_ORIGINS:
        if text.count(old) != 1:
            raise RuntimeError(f"tiago_no_hand.urdf: expected one {old}; another example-robot-data version?")
        text = text.replace(old, new)
    path = Path(tmp) / "tiago_48_chain.urdf"
    path.write_text(text)
    return path


def tiago_sessions(tmp: Path, markers: int = 1) -> tuple[calib.Robot, dict[str, calib.Measurements]]:
    """FIGAROH's TIAGo robot (tool ``wrist_ft_tool_link``) and its four sessions by label, as the files
    are read (``markers=4``: the four points of the hand's rigid body) or marker 1 alone (FIGAROH's)."""
    robot = calib.load_robot(tiago_urdf(tmp), tool="wrist_ft_tool_link")
    out = {}
    for label, name in TIAGO_SESSIONS.items():
        meas = calib.load_measurements(DATA / "tiago-mocap" / name, robot=robot)
        if markers == 1:
            meas = calib.Measurements(q=meas.q, joint_names=meas.joint_names, position=meas.markers[:, 0])
        out[label] = meas
    return robot, out


def narrow_campaign(seed: int, n_train: int = 43,
                    n_test: int = 40) -> tuple[calib.Robot, calib.Measurements, calib.Measurements]:
    """The open reproduction of a real humanoid campaign used by the tests and
    ``benchmarks/narrow.py``: TALOS torso + left arm (``talos_reduced``, tool
    ``gripper_left_base_link``, 9 joints), 1 mm / 2 mrad random errors, an instrument 2 m away,
    poses within +-0.25 rad of mid-range, 0.5 mm noise and a 2 mrad sin(2q) transmission error.

    Returns:
        ``(robot, train, test)``: ``n_train`` and ``n_test`` poses of the same simulated robot.
    """
    robot = calib.load_robot(robot="talos_reduced", tool="gripper_left_base_link")
    meas = calib.simulate(robot, n_train + n_test, errors="random", noise=5e-4, seed=seed, joint_span=0.25,
                          transmission=2e-3, rotation_error=2e-3)
    return robot, meas.subset(np.arange(n_train)), meas.subset(np.arange(n_train, n_train + n_test))
