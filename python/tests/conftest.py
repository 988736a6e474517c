"""Shared fixtures of the Python tests. CTest sets PYTHONPATH to the build tree's package and
MIRRORCAL_TEST_DATA_DIR to datasets/testdata (test data paths come from CMake)."""
import os
import pathlib

import numpy as np
import pytest

import mirrorcal as mc

REPO = pathlib.Path(__file__).resolve().parents[2]
DATA = pathlib.Path(os.environ.get("MIRRORCAL_TEST_DATA_DIR", REPO / "datasets" / "testdata"))

# The simulated calibration of these tests: mirror 0 of the default cell turned 1 deg about its
# horizontal axis and shifted 10 mm along x, rendered at every 4th pixel (a 16th of the points).
TRUE_ROT_H_DEG = 1.0
TRUE_SHIFT_M = 0.01
DECIMATION = 4


@pytest.fixture(scope="session")
def sample_capture_dir():
    return DATA / "sample_capture"


@pytest.fixture(scope="session")
def simulated():
    displacement = mc.MirrorDisplacement(rot_horizontal_rad=np.deg2rad(TRUE_ROT_H_DEG),
                                         translation_m=[TRUE_SHIFT_M, 0.0, 0.0])
    return mc.simulate_calibration(mc.default_cell(), displacement, seed=3,
                                   render=mc.RenderOptions(decimation=DECIMATION))


@pytest.fixture(scope="session")
def calibrated(simulated):
    """The calibration of the simulated capture (computed once per session)."""
    return mc.calibrate_capture(simulated.cell, simulated.capture)
