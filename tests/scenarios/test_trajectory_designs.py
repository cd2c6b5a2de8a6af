"""The shorter designs in a scenario: T3, R1 and a CSV path acquire and register; only T1/T2
can be subsampled from the dense scan; a bad CSV is a schema error naming the file."""

import pytest

from scenarios.errors import ScenarioError
from scenarios.overrides import with_values
from scenarios.registration.acquire import Acquirer
from scenarios.registration.runner import run
from scenarios.schema import load
from scenarios.shipped import REGISTRATION_FILES
from sim.trajectories import pattern

SCENARIO = REGISTRATION_FILES / "model_eye_T1_S1.toml"
FAST = {"world": "ideal", "trajectory.source": "acquired", "trajectory.spacing": "S3",
        "oct.grid": [256, 64]}


def test_only_t1_and_t2_are_subsampled():
    with pytest.raises(ScenarioError, match="source = 'acquired'"):
        with_values(load(SCENARIO), {"trajectory.name": "T3"})


def test_a_line_path_is_judged_against_the_dense_reference():
    with pytest.raises(ScenarioError, match="dense_grid"):
        with_values(load(SCENARIO), FAST | {"trajectory.name": "R1",
                                           "evaluation.reference": "trajectory"})


@pytest.mark.parametrize("text, words", [("1,2\n", ">= 2 rows"), ("1,2,3\n4,5,6\n", "two"),
                                         ("a,b\nc,d\n", "readable")])
def test_a_bad_csv_is_a_schema_error_naming_the_file(tmp_path, text, words):
    path = tmp_path / "path.csv"
    path.write_text(text)
    with pytest.raises(ScenarioError, match="path.csv") as info:
        with_values(load(SCENARIO), FAST | {"trajectory.name": str(path)})
    assert words in str(info.value)


@pytest.mark.slow
def test_the_designs_acquire_and_register(tmp_path):
    path = tmp_path / "path.csv"
    path.write_text("# x_mm, y_mm\n0,0\n2,0\n2,2\n-2,2\n-2,-2\n4,0.3\n")
    acquirer, figures = Acquirer(), {}
    for name in ("T3", "R1", str(path)):
        f = run(with_values(load(SCENARIO), FAST | {"trajectory.name": name}), acquirer).figures
        assert f["tre_um"] < 1000.0 and f["n_iioct_points"] > 50, (name, f["tre_um"])
        figures[name] = f
    t3 = pattern("T3", 300e-6, (4e-3, 0.3e-3))
    assert figures["T3"]["acquisition_time_s"] == pytest.approx(
        t3.acquisition_time(300e-6 * 40.0))
