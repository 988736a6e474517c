"""H_m, H_S and transform_points: properties and the zero-copy paths."""
import numpy as np
import pytest

import mirrorcal as mc


def test_reflection_is_an_improper_involution():
    rng = np.random.default_rng(2)
    for _ in range(20):
        plane = mc.Plane(rng.normal(size=3), rng.uniform(0.1, 2.0))
        H = mc.reflection_matrix(plane)
        np.testing.assert_allclose(H @ H, np.eye(4), atol=1e-12)
        assert np.linalg.det(H[:3, :3]) == pytest.approx(-1.0, abs=1e-12)
        p = rng.normal(size=3)
        on_plane = p - plane.signed_distance(p) * plane.n  # fixed points of H_m
        np.testing.assert_allclose(mc.transform_points(H, on_plane[None, :])[0], on_plane, atol=1e-12)


def test_tilt_transform_composes():
    r = 0.06
    np.testing.assert_allclose(mc.tilt_transform(0.0, r), np.eye(4), atol=1e-15)
    np.testing.assert_allclose(mc.tilt_transform(0.3, r) @ mc.tilt_transform(0.2, r),
                               mc.tilt_transform(0.5, r), atol=1e-12)
    np.testing.assert_allclose(mc.TiltUnitModel.paper(r).T_base_tilted(0.4),
                               mc.tilt_transform(0.4, r), atol=1e-12)


def test_transform_points_in_place_and_conversions():
    rng = np.random.default_rng(3)
    P = rng.normal(size=(1000, 3))
    T = mc.tilt_transform(0.7, 0.06)
    expected = P @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(mc.transform_points(T, P), expected, atol=1e-12)
    # Other dtypes and layouts are converted (one copy by numpy) and give the same numbers.
    np.testing.assert_allclose(mc.transform_points(T, np.asfortranarray(P)), expected, atol=1e-12)
    np.testing.assert_allclose(mc.transform_points(T, P.astype(np.float32)), expected, atol=1e-5)
    # In place: the result is the array given as `out`, even when it is the input.
    Q = P.copy()
    res = mc.transform_points(T, Q, out=Q)
    assert np.shares_memory(res, Q)
    np.testing.assert_allclose(Q, expected, atol=1e-12)
    with pytest.raises(mc.InputError) as e:
        mc.transform_points(T, P, out=np.zeros((1000, 3), dtype=np.float32))
    assert e.value.field == "out"
    with pytest.raises(mc.InputError) as e:
        mc.transform_points(T, np.zeros((5, 4)))
    assert (e.value.file, e.value.field) == ("<array>", "points")
