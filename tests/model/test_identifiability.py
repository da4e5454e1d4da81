"""Identifiability: the seed's planar x-model, exact aliases, and the complete parametrisation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import calib
from calib.model.identifiability import analyse_columns


def _seed_x_model() -> np.ndarray:
    """The paper's x-model over its 36-point grid, columns [eps_x1, eps_th1, eps_x2, eps_th2]."""
    t1, t2 = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 6), np.linspace(-3 * np.pi / 4, 3 * np.pi / 4, 6))
    t1, t2 = t1.ravel(), t2.ravel()
    s12 = 2 / 5 * np.sin(t1 + t2)
    return np.column_stack([-np.ones_like(t1), s12 + 9 / 20 * np.sin(t1), -np.ones_like(t1), s12])


def test_seed_x_model_eps_x2_absorbed_by_eps_x1():
    W = _seed_x_model()
    assert W.shape == (36, 4)
    a = analyse_columns(W)
    assert a.rank == 3
    assert a.kept.tolist() == [0, 1, 3]
    assert a.dependent.tolist() == [2]
    np.testing.assert_allclose(a.absorbed_by[2], [1.0, 0.0, 0.0], rtol=0, atol=1e-12)
    assert a.residual_norms[2] < 1e-14
    assert np.all(a.residual_norms[[0, 1, 3]] > 1e-3)
    # independent check: C^T C of the paper's model is singular, of rank 3
    assert np.linalg.matrix_rank(W.T @ W) == 3


def test_analyse_columns_detects_hidden_combination():
    """A column that is a combination of two earlier ones (not a copy) is reported with its beta."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((50, 3))
    W = np.column_stack([A[:, 0], A[:, 1], 0.3 * A[:, 0] - 2.0 * A[:, 1], A[:, 2]])
    a = analyse_columns(W)
    assert a.kept.tolist() == [0, 1, 3]
    np.testing.assert_allclose(a.absorbed_by[2], [0.3, -2.0, 0.0], atol=1e-12)


def _one_column_at_a_time(W, tol):
    """The definition, on W itself: column i is kept when the kept columns before it with it have
    a smallest singular value above tol times the largest of W."""
    smax = np.linalg.norm(W, 2)
    kept = []
    for i in range(W.shape[1]):
        s = np.linalg.svd(W[:, kept + [i]], compute_uv=False)
        if len(s) == len(kept) + 1 and s[-1] > tol * smax:
            kept.append(i)
    return kept


@pytest.mark.parametrize(("seed", "m"), [(0, 40), (1, 40), (2, 40), (3, 12), (4, 12), (5, 30)])
def test_analyse_columns_equals_the_definition(seed, m):
    """Exact aliases, near ones (just above and below the threshold), a zero and a repeated column,
    tall and wide matrices: the triangularised test keeps exactly the columns the definition keeps."""
    rng = np.random.default_rng(seed)
    n = 30
    W = rng.standard_normal((m, n))
    for j in rng.choice(np.arange(3, n), 8, replace=False):
        src = rng.choice(j, 3, replace=False)
        W[:, j] = W[:, src] @ rng.standard_normal(3) + rng.choice([0.0, 1e-12, 1e-7, 1e-3]) * rng.standard_normal(m)
    W[:, rng.integers(n)] = 0.0
    W[:, 5] = W[:, 2]
    an = analyse_columns(W, 1e-9)
    assert an.kept.tolist() == _one_column_at_a_time(W, 1e-9)
    assert len(an.dependent) >= 2 and sorted(an.kept.tolist() + an.dependent.tolist()) == list(range(n))


def test_analyse_columns_zero_matrix():
    a = analyse_columns(np.zeros((5, 3)))
    assert a.rank == 0 and a.dependent.tolist() == [0, 1, 2]


def _n_revolute(robot):
    return sum(j.kind in ("revolute", "continuous") for j in robot.chain)


def _expected_solved(robot) -> int:
    """Complete parametrisation (docs/error-model.md): 6 base + 4 per revolute after the first + 2 per
    prismatic + 3 tool (the first joint is a revolute for all robots here)."""
    n_rev = _n_revolute(robot)
    n_pri = sum(j.kind == "prismatic" for j in robot.chain)
    assert robot.chain[0].kind in ("revolute", "continuous")
    return 6 + 4 * (n_rev - 1) + 2 * n_pri + 3


@pytest.mark.parametrize(
    "name, n_solved, n_identifiable",
    [("ur5", 29, 27), ("panda", 33, 31), ("arm_continuous", 17, None)],
)
def test_complete_parametrisation_sizes(robots, name, n_solved, n_identifiable):
    robot = robots[name]
    meas = calib.simulate(robot, 60, errors="random", seed=7)
    problem = calib.build_problem(robot, meas)
    layout = problem.layout
    assert len(problem.solved) == n_solved == _expected_solved(robot)
    assert len(problem.aliases) == layout.size - n_solved
    assert sorted(problem.solved.tolist() + problem.aliases.tolist()) == list(range(layout.size))
    # the first joint's frame is entirely an alias of the instrument frame
    first = set(range(layout.joint_slice(0).start, layout.joint_slice(0).stop))
    assert first <= set(problem.aliases.tolist())
    result = problem.solve()
    if n_identifiable is not None:
        assert len(problem.identifiable) == n_identifiable == result.n_identifiable
    assert sum(p.identifiable for p in result.parameters) == result.n_identifiable


def test_ur5_alias_count(ur5):
    meas = calib.simulate(ur5, 60, errors="random", seed=8)
    problem = calib.build_problem(ur5, meas)
    assert len(problem.aliases) == 16  # 45 - (6 + 4 * 5 + 3)
    assert len(problem.solved) == 29
    problem.solve()
    assert len(problem.identifiable) == 27
    assert len(problem.unresolved) == 2


def test_aliases_are_exact_at_a_perturbed_geometry(ur5):
    """Every structural alias is, in tangent coordinates, a combination of solved columns at a
    random (non-nominal) geometry: removing it loses nothing."""
    meas = calib.simulate(ur5, 60, errors="random", seed=9)
    problem = calib.build_problem(ur5, meas)
    rng = np.random.default_rng(1)
    ev = problem.evaluator
    ev.set_parameters(1e-2 * rng.standard_normal(problem.layout.size), problem.base0)
    _, J = ev.positions_and_jacobian(problem.Q, tangent=True)
    W = J.reshape(-1, J.shape[-1]) * problem.col_scale
    Ws, Wa = W[:, problem.solved], W[:, problem.aliases]
    beta, *_ = np.linalg.lstsq(Ws, Wa, rcond=None)
    resid = np.linalg.norm(Ws @ beta - Wa, axis=0) / np.linalg.norm(W, 2)
    assert resid.max() < 1e-12, resid.max()


def test_scara_fix_base_makes_joint1_identifiable(scara):
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    free = calib.build_problem(scara, meas)
    fixed = calib.build_problem(scara, meas, fix_base=True)
    j1 = [n for n in free.layout.names if n.startswith("joint1.")]
    assert not set(j1) & set(free.names(free.solved))
    assert not set(j1) & set(free.names(free.identifiable))
    assert not any(n.startswith("base.") for n in fixed.names(fixed.solved))
    ident = set(fixed.names(fixed.identifiable))
    assert {"joint1.tx", "joint1.ty", "joint1.rx", "joint1.ry"} <= ident
    # SCARA complete parametrisation: 6 base + 4 (joint2) + 2 (prismatic joint3) + 3 tool
    assert len(free.solved) == 15 == _expected_solved(scara)
    # fix_base: joint 1's four are added and the six base ones removed
    assert len(fixed.solved) == 15 - 6 + 4


def test_planar_scara_data_components_xy(scara):
    """With planar x/y measurements only, fewer parameters are identifiable than with xyz."""
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    xyz = calib.build_problem(scara, meas)
    xy = calib.build_problem(scara, meas, components="xy")
    assert len(xy.identifiable) < len(xyz.identifiable)
    result = xy.solve()
    assert result.rms_after < 1e-9


def test_absorbed_by_reported_for_every_non_identifiable(ur5):
    meas = calib.simulate(ur5, 60, errors="random", seed=10)
    result = calib.identify(ur5, meas)
    for p in result.parameters:
        if p.identifiable:
            assert p.absorbed_by == {}
        else:
            assert p.std is None
            assert p.absorbed_by, p.name
            names = {q.name for q in result.parameters if q.identifiable}
            assert set(p.absorbed_by) <= names


def test_scara_parallel_axes_base_z_and_tool_z_not_both_identifiable(scara):
    """The seed's errors keep every SCARA axis exactly parallel to the base z axis, so the tool frame's
    z is the base's at every pose: base.tz and tool.z have identical columns at the true geometry and
    the data determine only their sum (ParameterEstimate.identifiable's docstring)."""
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1), noise=1e-5, seed=0)
    problem = calib.build_problem(scara, meas)
    truth = calib.KinematicEvaluator(scara)
    truth.set_parameters(meas.extras["true_parameters"], pin.SE3.Identity())
    _, J = truth.positions_and_jacobian(problem.Q)
    J = J.reshape(-1, J.shape[-1])
    lay = problem.layout
    np.testing.assert_allclose(J[:, lay.index("base.tz")], J[:, lay.index("tool.z")], atol=1e-15)  # the premise
    result = problem.solve()
    assert not (result.parameter("base.tz").identifiable and result.parameter("tool.z").identifiable)
    assert all(p.std < 1.0 for p in result.parameters if p.std is not None)


def test_natural_report_keeps_joint_offsets_before_their_aliases(scara, ur5):
    """The natural-order report keeps the SCARA's joint-2 offset and reports the rotated link-2
    vector (joint 3's translation perpendicular to link 2) as its alias: a translation d there is an
    offset change d / l2 (l2 = 0.40 m). On a UR5, the offsets of the parallel joints are kept."""
    meas = calib.simulate(scara, errors="seed", grid=(6, 6, 1))
    result = calib.identify(scara, meas)
    nat = result.identifiability
    assert nat["order"] == "natural"
    assert "joint2.rz" in nat["identifiable"]
    assert "joint3.ty" not in nat["identifiable"]
    coef = nat["absorbed_by"]["joint3.ty"]["joint2.rz"]
    assert abs(coef - 1 / 0.40) < 0.02, coef
    # the joint-2 translation perpendicular to link 1 is the joint-1 rotation (the base's here)
    # minus the joint-2 offset, both by d / l1, l1 the real link length (0.45 m + joint2.tx)
    c = nat["absorbed_by"]["joint2.ty"]
    l1 = 0.45 + result.parameter("joint2.tx").value
    assert abs(c["base.rz"] - 1 / l1) < 1e-3 and abs(c["joint2.rz"] + 1 / l1) < 1e-3, (c, l1)

    result = calib.identify(ur5, calib.simulate(ur5, 60, errors="random", seed=4))
    nat = result.identifiability
    for j in ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint"):
        offset = f"{j}.rz" if j == "wrist_2_joint" else f"{j}.ry"
        assert offset in nat["identifiable"], offset
        # in the exported (complete) parametrisation the same offset is an exact alias
        assert not result.parameter(offset).identifiable
    assert len(nat["identifiable"]) == result.n_identifiable == 27


def test_natural_report_of_a_small_campaign_spans_the_fitted_parameters(ur5):
    """16 poses give fewer rows (48) than fitted plus all parameters: the natural report must still
    project on the triangular factor (it took the raw rows and called every parameter weakly
    determined). Its identifiable parameters are a basis of what the fit determined: as many as
    were fitted, nothing weakly determined on noise-free data with the complete model."""
    meas = calib.simulate(ur5, 16, errors="random", seed=11)
    result = calib.identify(ur5, meas, model="full")
    nat = result.identifiability
    assert len(nat["identifiable"]) == result.n_identifiable > 20
    assert nat["weakly_determined"] == []
    named = set(nat["identifiable"]) | set(nat["absorbed_by"])
    assert named == {p.name for p in result.parameters}
