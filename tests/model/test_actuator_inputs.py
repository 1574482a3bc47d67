"""The APAM model's inputs and outputs: no NaN, inf or floating-point warning, types and
broadcasting, and validation that names the field."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from apam_gym.model.actuator import VACUUM_PA, Apam
from tests.model.actuator_references import GEOMETRIES, paper_apam, reference_terms


@pytest.mark.parametrize(("R", "L0"), GEOMETRIES)
@pytest.mark.parametrize("cells", [1, 4])
def test_finite_without_floating_point_warnings(R, L0, cells):
    a = Apam(radius=R, membrane_length=L0, cells=cells)
    full = cells * L0
    lengths = np.concatenate([np.geomspace(1e-6, full, 150),
                              [a.contact_length, a.critical_length, np.nextafter(full, 0), full]])
    lengths = np.sort(lengths)[:, None, None]
    p_in = np.concatenate([[VACUUM_PA], np.linspace(VACUUM_PA, 1e5, 24), [0.0]])[None, :, None]
    p_out = np.concatenate([[0.0], np.linspace(0, 1e5, 21)])[None, None, :]
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        results = {
            "outer_volume": a.outer_volume(lengths),
            "inner_volume": a.inner_volume(lengths),
            "d_outer_volume": a.d_outer_volume(lengths),
            "d2_outer_volume": a.d2_outer_volume(lengths),
            "tension": a.tension(lengths, p_in, p_out),
            "stiffness": a.stiffness(lengths, p_in, p_out),
            "rest_length": a.rest_length(p_in[0], p_out[0]),
        }
        tension = results["tension"]
        stiffness = np.broadcast_to(results["stiffness"], tension.shape)
        ok = stiffness > 0
        p_in_b, p_out_b = a.pressures_for(np.broadcast_to(lengths, tension.shape)[ok],
                                          tension[ok], stiffness[ok])
        results["pressures_for"] = np.stack([p_in_b, p_out_b])
        critical, contact = a.critical_length, a.contact_length
    for name, value in results.items():
        assert np.all(np.isfinite(value)), name
    assert results["tension"].shape == (lengths.shape[0], p_in.shape[1], p_out.shape[2])
    assert results["rest_length"].shape == (p_in.shape[1], p_out.shape[2])
    assert np.all(results["stiffness"] >= 0)
    assert np.all(results["inner_volume"] > 0)
    assert math.isfinite(critical) and math.isfinite(contact)


def test_scalar_in_python_float_out():
    a = paper_apam()
    for value in (a.outer_volume(0.02), a.inner_volume(0.02), a.d_outer_volume(0.02),
                  a.d2_outer_volume(0.02), a.tension(0.02, 0, 1e3), a.stiffness(0.02, 0, 1e3),
                  a.rest_length(0, 1e3), a.critical_length, a.contact_length,
                  a.outer_volume(np.float64(0.03)), a.outer_volume(0), a.area, a.max_length):
        assert type(value) is float
    assert a.outer_volume(0) == 0.0


def test_arrays_broadcast():
    a = paper_apam()
    lengths = np.linspace(0.005, 0.035, 5)[:, None]
    p_in, p_out = np.linspace(-5e4, 0, 3), np.full(3, 4e4)
    tension = a.tension(lengths, p_in, p_out)
    stiffness = a.stiffness(lengths, p_in, p_out)
    assert tension.shape == stiffness.shape == (5, 3)
    # element (i, j) is eq. 4 / 5 at lengths[i] and pressures j (both regimes)
    _, slope, curvature = reference_terms(lengths)
    scale = np.abs(p_in) * a.area + np.abs(p_in - p_out) * np.abs(slope)
    np.testing.assert_array_less(np.abs(tension - (-p_in * a.area + (p_in - p_out) * slope)),
                                 1e-14 * scale)
    np.testing.assert_allclose(stiffness, (p_in - p_out) * curvature, rtol=1e-14)
    assert a.outer_volume([0.01, 0.02]).shape == (2,)
    assert a.d_outer_volume(np.zeros((2, 3))).shape == (2, 3)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"radius": 0.0254, "membrane_length": 0.0508}, "membrane_length"),  # = 2 R
        ({"radius": 0.0254, "membrane_length": 0.06}, "membrane_length"),
        ({"radius": 0.0, "membrane_length": 0.0381}, "radius"),
        ({"radius": -0.0254, "membrane_length": 0.0381}, "radius"),
        ({"radius": float("nan"), "membrane_length": 0.0381}, "radius"),
        ({"radius": float("inf"), "membrane_length": 0.0381}, "radius"),
        ({"radius": 0.0254, "membrane_length": 0.0}, "membrane_length"),
        ({"radius": 0.0254, "membrane_length": -0.01}, "membrane_length"),
        ({"radius": 0.0254, "membrane_length": float("nan")}, "membrane_length"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": 0}, "cells"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": -2}, "cells"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": 1.5}, "cells"),
        ({"radius": 0.0254, "membrane_length": 0.0381, "cells": True}, "cells"),
        ({"radius": "0.0254", "membrane_length": 0.0381}, "radius"),
    ],
)
def test_invalid_geometry_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Apam(**kwargs)


def test_membrane_length_message_says_why():
    with pytest.raises(ValueError, match=r"membrane_length must be < 2 \* radius"):
        Apam(radius=0.0254, membrane_length=0.0508)
    # just inside the limit is a valid geometry
    Apam(radius=0.0254, membrane_length=np.nextafter(0.0508, 0))


def test_geometry_is_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        Apam(0.0254, 0.0381)  # type: ignore[misc]
    a = paper_apam()
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.radius = 0.03  # type: ignore[misc]
    assert a.cells == 1
    assert Apam(radius=0.0254, membrane_length=0.0381, cells=np.int64(2)).contact_length == (
        pytest.approx(2 * a.contact_length, rel=1e-15))


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda a: a.outer_volume(-1e-9), "length"),
        (lambda a: a.outer_volume(np.nan), "length"),
        (lambda a: a.d_outer_volume([0.01, np.inf]), "length"),
        (lambda a: a.d2_outer_volume([0.01, -0.01]), "length"),
        (lambda a: a.tension(-0.01, 0.0, 1e3), "length"),
        (lambda a: a.tension(np.nan, 0.0, 1e3), "length"),
        (lambda a: a.stiffness(-0.01, 0.0, 1e3), "length"),
        (lambda a: a.tension(0.02, 0.0, -1.0), "p_out"),
        (lambda a: a.tension(0.02, 0.0, -1e-9), "p_out"),
        (lambda a: a.stiffness(0.02, 0.0, [1e3, -1.0]), "p_out"),
        (lambda a: a.rest_length(0.0, -1.0), "p_out"),
        (lambda a: a.tension(0.02, VACUUM_PA - 1, 1e3), "p_in"),
        (lambda a: a.stiffness(0.02, -2e5, 1e3), "p_in"),
        (lambda a: a.rest_length(-101325.5, 1e3), "p_in"),
        (lambda a: a.tension(0.02, np.nan, 1e3), "p_in"),
        (lambda a: a.tension(0.02, 0.0, np.inf), "p_out"),
    ],
)
def test_invalid_inputs_name_the_field(call, field):
    with pytest.raises(ValueError, match=field):
        call(paper_apam())


def test_limits_themselves_are_valid_inputs():
    a = paper_apam()
    assert VACUUM_PA == -101325.0
    assert math.isfinite(a.tension(0.0, VACUUM_PA, 0.0))
    assert a.outer_volume(0.0) == 0.0
    assert a.stiffness(0.02, VACUUM_PA, 0.0) > 0
