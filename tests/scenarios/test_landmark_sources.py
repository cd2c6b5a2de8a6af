"""``pipeline.landmarks = "auto"``: the fovea and ONH of the initial alignment found in each
cloud; the fiducials stay the annotator's, so the run is judged on the same points."""

import pytest

from scenarios.overrides import with_values
from scenarios.registration.acquire import Acquirer
from scenarios.registration.runner import run
from scenarios.schema import load
from scenarios.shipped import REGISTRATION_FILES

pytestmark = pytest.mark.slow      # registration runs of the simulator

FAST = {"world": "ideal", "evaluation.reference": "trajectory"}


# one ICP iteration at the paper's 20 µm: the initial alignment, all but untouched
ALIGNMENT_ONLY = {"pipeline.icp.max_iterations": 1, "pipeline.icp.coarse_distance_um": None}


@pytest.fixture(scope="module")
def runs():
    """{(landmarks, alignment only): run} of model eye T2 S2 on one acquisition."""
    scn = load(REGISTRATION_FILES / "model_eye_T2_S2.toml")
    acquirer = Acquirer()
    return {(source, only): run(with_values(scn, FAST | {"pipeline.landmarks": source}
                                            | (ALIGNMENT_ONLY if only else {})), acquirer)
            for source in ("annotated", "auto") for only in (False, True)}


@pytest.fixture(scope="module")
def pair(runs):
    return runs["annotated", False], runs["auto", False]


def test_auto_landmarks_replace_the_annotated_ones_and_keep_the_fiducials(pair):
    annotated, auto = pair
    assert auto.figures["landmarks"] == "auto" and annotated.figures["landmarks"] == "annotated"
    a, b = annotated.figures["annotation_error_um"], auto.figures["annotation_error_um"]
    assert a["fiducials_oct"] == b["fiducials_oct"] and a["fiducials_iioct"] == b["fiducials_iioct"]
    assert a["fovea_oct"] != b["fovea_oct"]
    for key in ("fovea_oct", "onh_oct", "fovea_iioct", "onh_iioct"):   # detection errors
        assert b[key] < 100.0, (key, b[key])


def test_auto_landmarks_align_about_as_well_as_annotated_ones(runs):
    """The landmarks' job is the initial alignment (what ICP then does with a start is its own
    affair: a few µm of start move its end by 100s of µm on these caps, README)."""
    annotated, auto = runs["annotated", True], runs["auto", True]
    assert auto.figures["tre_um"] < 1.2 * annotated.figures["tre_um"] + 10.0
    assert runs["auto", False].figures["tre_um"] < 500.0          # and it registers
