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
integrator is now the batch engine's (``AdaptiveWorld``: the batch's compiled member
forces, ground joints and statics, its substeps chosen as World chose them), where it was
World's Python force callbacks and contact shapes. Its runs take the recorded substeps
exactly and agree with the recording to rounding: measured at most 7e-12 of each array's
scale (Tower's observation; positions 5e-13, pressures 4e-16), checked to 1e-10, which a
changed force law, substep choice or limit (1e-3 or more) cannot pass.

Rewritten since (``python -m tests.golden --write``, the physics meant to change): the
tower's four runs, when its rigid chord became second order (``truss.RIGID_ERROR_BIAS``,
``substep_kernels._rigid_tensions``: its observations moved by up to 0.02 of their scale);
every other run was reproduced bit for bit before the rewrite.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import golden

STORED = np.load(golden.PATH)
SAME_MACHINE = str(STORED["fingerprint"]) == golden.fingerprint()
# the adaptive runs' agreement with their recording, relative to each array's scale (the
# module docstring)
MERGED_ADAPTIVE_RTOL = 1e-10


@pytest.mark.parametrize("name", list(golden.runs()))
def test_trajectory_reproduced(name: str) -> None:
    recorded = golden.record(name)
    for key, value in recorded.items():
        expected = STORED[f"{name}/{key}"]
        assert value.shape == expected.shape, f"{name}/{key}"
        exact = value.dtype.kind in "biu"  # (substeps, flags)
        if exact or (SAME_MACHINE and not name.endswith("/adaptive")):
            np.testing.assert_array_equal(value, expected, err_msg=f"{name}/{key}")
        else:
            rtol = MERGED_ADAPTIVE_RTOL if SAME_MACHINE else 1e-6
            finite = np.isfinite(expected)
            np.testing.assert_array_equal(np.isfinite(value), finite, err_msg=f"{name}/{key}")
            scale = np.max(np.abs(expected[finite]), initial=1.0)
            np.testing.assert_allclose(value[finite], expected[finite], rtol=rtol, atol=rtol * scale,
                                       err_msg=f"{name}/{key}")
