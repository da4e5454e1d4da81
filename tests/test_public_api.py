"""The public surface, pinned (as SciPy's ``test_public_api`` pins its own): the names of ``calib``, the
names each subpackage declares in ``__all__``, and every module of the package, each either public or
internal. A new module, a name added to or dropped from a namespace, fails here until it is decided on.
The deprecated paths of the earlier flat layout warn and forward."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import pytest

import calib

#: ``calib``'s names: the exceptions and the lazily imported API
TOP_LEVEL = {
    "Accuracy", "ArgumentError", "CalibError", "Calibration", "CalibrationResult", "CompensationResult",
    "Constraints", "DataError", "ExportError", "IdentificationError", "IdentificationProblem", "InputFileError",
    "JointLimitError", "KinematicEvaluator", "Measurements", "OutputError", "OutputExistsError",
    "ParameterEstimate", "ParameterLayout", "Plan", "Robot", "URDFError", "UnknownFrameError",
    "UnknownJointError", "UnknownRobotError", "UnknownSessionError", "build_problem", "calibrated_urdf",
    "compensate", "detect_board", "identify", "known_robots", "load_calibration", "load_measurements", "load_robot",
    "plan_poses", "predict_accuracy", "robot_from_xml", "save_calibration", "save_measurements", "simulate",
    "summary", "Verification", "verify",
}
#: each subpackage's ``__all__``
SUBPACKAGES = {
    "calib._util": set(),
    "calib.model": {"KinematicEvaluator", "ParameterLayout"},
    "calib.data": {"Measurements", "detect_board", "load_measurements", "save_measurements"},
    "calib.identification": {"IdentificationProblem", "build_problem", "identify", "identify_checked"},
    "calib.identification.selection": {"Selection", "select_model"},
    "calib.verification": {"Verification", "verify"},
    "calib.compensation": {"CompensationResult", "compensate"},
    "calib.planning": {"Accuracy", "Constraints", "Plan", "plan_poses", "predict_accuracy"},
    "calib.ros": {"export_calibration"},
    "calib.report": {"summary", "write_report"},
    "calib.cli": {"main"},
    "calib.simulation": {"simulate"},
}
#: modules users may import: the layers' packages, the top-level modules, the deprecated paths
PUBLIC_MODULES = {"calib.calibration", "calib.exceptions", "calib.result", "calib.robot",
                  *SUBPACKAGES} - {"calib._util"}
DEPRECATED = {"calib.measurements": ("calib.data", "load_measurements"),
              "calib.export": ("calib.calibration", "save_calibration"),
              "calib.plan": ("calib.planning", "plan_poses")}
#: every other module: internal, imported by calib itself (their names may change without notice)
INTERNAL_MODULES = {
    "calib._util", "calib._util.files", "calib._util.lazy", "calib._util.output", "calib._util.progress",
    "calib._util.text", "calib.simulation.campaigns", "calib.simulation.rendering",
    "calib.model.camera", "calib.model.evaluator", "calib.model.identifiability", "calib.model.jointterms",
    "calib.model.layout",
    "calib.model.parametrisation", "calib.model.registration", "calib.model.sampling", "calib.model.so3",
    "calib.data.boards", "calib.data.checks", "calib.data.columns", "calib.data.corners", "calib.data.detection",
    "calib.data.intrinsics", "calib.data.csvread", "calib.data.csvwrite", "calib.data.dialect",
    "calib.data.measurements", "calib.data.npz", "calib.data.sockets", "calib.data.tables",
    "calib.identification.analysis", "calib.identification.assembly", "calib.identification.camera",
    "calib.identification.checked", "calib.identification.corners", "calib.identification.handeye",
    "calib.identification.diagnosis", "calib.identification.gauge", "calib.identification.gauss_newton",
    "calib.identification.kinematics", "calib.identification.outcome", "calib.identification.pipeline",
    "calib.identification.problem", "calib.identification.residuals", "calib.identification.rows",
    "calib.identification.solver", "calib.identification.start", "calib.identification.weights",
    "calib.identification.selection.choice", "calib.identification.selection.crossval",
    "calib.identification.selection.folds", "calib.identification.selection.terms",
    "calib.verification.check", "calib.verification.files", "calib.verification.plot",
    "calib.verification.prediction", "calib.verification.suspects", "calib.verification.text",
    "calib.compensation.correction", "calib.compensation.files", "calib.compensation.ik",
    "calib.compensation.ikbatch",
    "calib.ros.formats", "calib.ros.urkinematics", "calib.ros.yamltext",
    "calib.planning.accuracy", "calib.planning.design", "calib.planning.doptimal", "calib.planning.ioptimal",
    "calib.planning.plan", "calib.planning.targets",
    "calib.report.camera", "calib.report.camerapage", "calib.report.data", "calib.report.page", "calib.report.text",
    "calib.cli.__main__", "calib.cli.args", "calib.cli.camera",
    "calib.cli.commands", "calib.cli.demo", "calib.cli.entry",
    "calib.cli.fleet",
    "calib.cli.parser",
}


def test_top_level_names_are_pinned_and_resolve():
    assert set(calib.__all__) == TOP_LEVEL and len(calib.__all__) == len(TOP_LEVEL) == 44
    for name in TOP_LEVEL:
        assert getattr(calib, name) is not None, name
    assert set(dir(calib)) >= TOP_LEVEL


@pytest.mark.parametrize("package", sorted(SUBPACKAGES))
def test_each_subpackage_declares_its_public_names(package):
    """A subpackage's ``__all__`` is what it exports; each name resolves, and where ``calib`` exports
    it too, to the same object."""
    module = importlib.import_module(package)
    assert set(module.__all__) == SUBPACKAGES[package]
    for name in module.__all__:
        value = getattr(module, name)
        if name in TOP_LEVEL:
            assert getattr(calib, name) is value, name
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        module.not_a_name  # noqa: B018


def test_every_module_is_public_or_internal():
    """A module added to the package, or one removed, must be put in one of the two lists above."""
    found = {m.name for m in pkgutil.walk_packages(calib.__path__, "calib.")}
    assert found == PUBLIC_MODULES | INTERNAL_MODULES | set(DEPRECATED)
    assert not PUBLIC_MODULES & INTERNAL_MODULES


def test_no_module_is_named_like_a_name_its_package_exports():
    """``compensation/compensate.py`` beside the function ``compensate`` would hide one of the two."""
    for package, names in {"calib": TOP_LEVEL, **SUBPACKAGES}.items():
        children = {m.name.rpartition(".")[2] for m in pkgutil.iter_modules(importlib.import_module(package).__path__)}
        assert not children & names, (package, children & names)


@pytest.mark.parametrize("old", sorted(DEPRECATED))
def test_the_flat_layout_paths_warn_and_forward(old, monkeypatch):
    new, name = DEPRECATED[old]
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match=f"{old} is deprecated: use {new}"):
        module = importlib.import_module(old)
    assert getattr(module, name) is getattr(importlib.import_module(new), name)
    with pytest.raises(AttributeError):
        module.not_a_name  # noqa: B018


def test_the_report_module_s_other_names_warn_and_forward():
    """``calib.report`` was a module: its names other than the package's own still resolve, with a
    warning naming their module."""
    import calib.report.page

    with pytest.warns(DeprecationWarning, match="calib.report.PLOTS is deprecated: use calib.report.page.PLOTS"):
        plots = calib.report.PLOTS
    assert plots is calib.report.page.PLOTS
    with pytest.raises(AttributeError):
        calib.report.not_a_name  # noqa: B018


def test_the_wheel_ships_every_layer():
    """pyproject's package list takes every subpackage (a wheel of ``packages = ["calib"]`` alone
    installed calib without its layers)."""
    import fnmatch

    import tomllib
    from conftest import ROOT

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = {"calib"} | {m.name for m in pkgutil.walk_packages(calib.__path__, "calib.") if m.ispkg}
    assert all(any(fnmatch.fnmatch(p, pattern) for pattern in include) for p in packages), packages
