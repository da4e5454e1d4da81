"""Simulated campaigns that the benchmarks and the tests share: realistic reproductions of real ones,
whose truth is known."""

from __future__ import annotations

import numpy as np

import calib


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
