"""The re-cut of issue 29 keeps the default paths' behaviour: every id's seeded episode
(``gym.make``, both integrators, goal mode) and the vector env's reproduce the
trajectories recorded before it (tests/golden.py, tests/data/golden.npz).

On the machine kind they were recorded on (the same CPU and numeric stack: the stored
fingerprint) they must agree bit for bit. numba compiles for the host CPU (its choice of
fused multiply-adds and vector widths), so elsewhere they agree to rounding, amplified
over the run: 1e-6 relative to each array's scale then, a thousand times the
integration error that would hide and far inside the accuracy bench's bound (0.1 mm on a
5 cm scale), while a changed force law, substep count or limit moves them by 1e-3 or
more.

One difference of the merged physics is stated here, not recorded over: the adaptive
World's apex stiffness now comes from the compiled statics the batch answers with (the
normal equations of the held constraints, where World took numpy's least squares), so in
its runs the apex stiffness and what is computed from it (the observation's stiffness
rows, the reward's stiffness term) agree with the recording to rounding: measured at most
2.2e-14 relative (Tripod), checked to 1e-12 relative. Its trajectory (positions,
pressures, lengths, tensions, substeps) is still bit for bit the recorded one.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import golden

STORED = np.load(golden.PATH)
SAME_MACHINE = str(STORED["fingerprint"]) == golden.fingerprint()
# (run, key) the merged statics move by rounding: the adaptive World's apex stiffness and
# what it enters (the module docstring)
MERGED_STATICS = {"apex_stiffness", "obs", "reward"}


@pytest.mark.parametrize("name", list(golden.runs()))
def test_trajectory_reproduced(name: str) -> None:
    recorded = golden.record(name)
    for key, value in recorded.items():
        expected = STORED[f"{name}/{key}"]
        assert value.shape == expected.shape, f"{name}/{key}"
        if SAME_MACHINE and not (name.endswith("/adaptive") and key in MERGED_STATICS):
            np.testing.assert_array_equal(value, expected, err_msg=f"{name}/{key}")
        elif SAME_MACHINE:
            np.testing.assert_array_equal(np.isfinite(value), np.isfinite(expected), err_msg=f"{name}/{key}")
            finite = np.isfinite(expected)
            np.testing.assert_allclose(value[finite], expected[finite], rtol=1e-12, atol=1e-12,
                                       err_msg=f"{name}/{key}")
        else:
            finite = np.isfinite(expected)
            np.testing.assert_array_equal(np.isfinite(value), finite, err_msg=f"{name}/{key}")
            scale = np.max(np.abs(expected[finite]), initial=1.0)
            np.testing.assert_allclose(value[finite], expected[finite], rtol=1e-6, atol=1e-6 * scale,
                                       err_msg=f"{name}/{key}")
