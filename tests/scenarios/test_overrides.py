"""Overrides (``--set``, ``--vary``): TOML values parsed, dotted keys applied, every changed
scenario validated before anything runs."""

import pytest

from scenarios.errors import ScenarioError
from scenarios.overrides import parse_assignment, with_value
from scenarios.schema import load
from scenarios.shipped import CALIBRATION_FILES
from scenarios.study import plan_study

BOARD = CALIBRATION_FILES / "board.toml"


def test_assignments_parse_toml_values():
    assert parse_assignment("calibration.n_points=4,9,20", many=True) == (
        "calibration.n_points", [4, 9, 20])
    assert parse_assignment("scanner.grid=[128,256,128],[256,512,256]", many=True) == (
        "scanner.grid", [[128, 256, 128], [256, 512, 256]])
    assert parse_assignment("scanner.scan_law=fan,telecentric", many=True)[1] == [
        "fan", "telecentric"]
    assert parse_assignment('tips.sources=["manual"]', many=False)[1] == [["manual"]]
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_assignment("calibration.n_points", many=True)


def test_changed_scenarios_are_validated_before_anything_runs():
    scn = load(BOARD)
    assert with_value(scn, "tips.manual_noise_um", 2.5).tips.manual_noise_um == 2.5
    with pytest.raises(ScenarioError, match="calibration.n_points"):
        plan_study(scn, "calibration.n_points", [9, 3], repeats=1)       # >= 4 points
    with pytest.raises(ScenarioError, match="sections"):
        with_value(scn, "calibrashun.n_points", 9)
    runs = plan_study(scn, "calibration.n_points", [4, 9], repeats=2)
    assert [(r.labels["value"], r.labels["seed"]) for r in runs] == [(4, 0), (4, 1), (9, 0),
                                                                     (9, 1)]
    assert runs[3].scenario.calibration.n_points == 9 and runs[3].scenario.seed == 1
