"""The joint box every sampler draws in (calib.model.sampling.joint_box): the URDF limits, a whole turn
for a revolute joint whose limits read (0, 0), and the samplers' draws within it."""

from __future__ import annotations

import numpy as np
from conftest import arm_urdf

import calib
from calib.model.jointterms import workspace_configurations
from calib.model.sampling import joint_box, sample_joints
from calib.planning.design import sample_configurations

#: the test arm with its last joint's <limit> carrying no bounds (Pinocchio reads 0, 0)
UNBOUNDED = arm_urdf(continuous=False).replace('<limit lower="-2.0" upper="2.0" effort="10" velocity="1"/>',
                                               '<limit effort="10" velocity="1"/>')


def test_joint_box_is_the_limits_and_a_whole_turn_where_they_read_zero():
    robot = calib.robot_from_xml(UNBOUNDED)
    lo, hi = robot.joint_limits(robot.chain_names)
    assert lo[2] == hi[2] == 0.0  # what Pinocchio reads of a <limit> without bounds
    box_lo, box_hi = joint_box(robot)
    np.testing.assert_array_equal(box_lo[:2], lo[:2])
    np.testing.assert_array_equal(box_hi[:2], hi[:2])
    assert (box_lo[2], box_hi[2]) == (-np.pi, np.pi)


def test_every_sampler_draws_within_the_box_and_turns_the_unbounded_joint():
    robot = calib.robot_from_xml(UNBOUNDED)
    lo, hi = joint_box(robot)
    q_sim = sample_joints(robot, 400, np.random.default_rng(0))
    q_plan = sample_configurations(robot, 400, seed=1)
    for q in (q_sim, q_plan):
        assert np.all(q >= lo) and np.all(q <= hi)
        assert np.ptp(q[:, 2]) > np.pi  # the joint turns over most of a turn, not stuck at 0
    # the workspace a calibration is used over is sample_joints without a margin: the same draws
    same = robot.configurations(robot.chain_names, sample_joints(robot, 400, np.random.default_rng(2), margin=0.0))
    np.testing.assert_array_equal(workspace_configurations(robot, 400, seed=2), same)
