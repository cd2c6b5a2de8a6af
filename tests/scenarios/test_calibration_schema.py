"""Calibration scenarios (seed 001) without running them: the shipped files validate, the schema
lists every problem, and the error statistics in closed form."""

import numpy as np
import pytest

from scenarios.calibration.evaluation import detection_errors, error_table
from scenarios.calibration.schema import CalibrationScenario
from scenarios.errors import ScenarioError
from scenarios.schema import load, parse
from scenarios.shipped import CALIBRATION_FILES

VOXEL = np.array([3e-3 / 512, 3.6e-6, 3e-3 / 512])


def test_shipped_calibration_scenarios_validate():
    names = sorted(p.stem for p in CALIBRATION_FILES.glob("*.toml"))
    assert names == ["board", "subretinal"]
    for p in CALIBRATION_FILES.glob("*.toml"):
        scn = load(p)
        assert isinstance(scn, CalibrationScenario) and scn.kind == "calibration"
        assert scn.calibration.n_points == 9 and scn.scanner.grid == (512, 1024, 512)


def test_calibration_schema_lists_every_problem():
    with pytest.raises(ScenarioError) as exc:
        parse({"name": "x", "kind": "calibration", "target": {"name": "cornea"},
               "calibration": {"n_points": 3}, "tips": {"sources": ["manual", "manual"]},
               "scanner": {"fan_mm": 3}})
    text = str(exc.value)
    for where in ("target.name", "calibration.n_points", "tips", "scanner.fan_mm"):
        assert where in text, text
    with pytest.raises(ScenarioError, match="kind: expected one of"):
        parse({"name": "x", "kind": "surgery"})


def test_error_table_closed_form():
    e = np.array([[3.0, -4.0, 0.0], [0.0, 0.0, 12.0], [np.nan, np.nan, np.nan]]) * 1e-6
    t = error_table(e, VOXEL)
    assert (t["n"], t["n_missing"]) == (2, 1)
    np.testing.assert_allclose(t["mean_um"], [1.5, 2.0, 6.0, 8.5])
    np.testing.assert_allclose(t["rmse_um"], [np.sqrt(4.5), np.sqrt(8.0), np.sqrt(72.0),
                                              np.sqrt((25 + 144) / 2)])
    np.testing.assert_allclose(t["std_um"], [1.5, 2.0, 6.0, 3.5])
    np.testing.assert_allclose(t["mean_vox"][:3], np.array(t["mean_um"][:3]) * 1e-6 / VOXEL)
    assert t["l2_um"][:2] == pytest.approx([5.0, 12.0]) and np.isnan(t["l2_um"][2])
    empty = error_table(np.full((2, 3), np.nan), VOXEL)
    assert empty["n"] == 0 and np.isnan(empty["mean_um"][3])


def test_detection_errors_split_bias_from_spread():
    shown = np.zeros((4, 3))
    found = np.array([[1.0, 10.0, 0.0], [-1.0, 10.0, 0.0], [1.0, 12.0, 0.0],
                      [-1.0, 8.0, 0.0]]) * 1e-6
    d = detection_errors(found, shown)
    np.testing.assert_allclose(d["bias_um"], [0.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d["std_um"], [1.0, np.sqrt(2.0), 0.0], atol=1e-12)
    np.testing.assert_allclose(d["mean_abs_um"], [1.0, 10.0, 0.0])
