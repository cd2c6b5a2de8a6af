"""Helpers shared by the scenario tests."""


def reduced_calibration(scn, n_targets=3, sources=("manual",), grid=(256, 512, 256)):
    """Half the voxels per axis, fewer targets: the same procedure in a few seconds."""
    return scn.model_copy(update={
        "scanner": scn.scanner.model_copy(update={"grid": grid}),
        "target": scn.target.model_copy(update={"n_targets": n_targets}),
        "tips": scn.tips.model_copy(update={"sources": sources})})
