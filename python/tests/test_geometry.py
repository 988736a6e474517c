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


def _trace_second_surface(u, n, d, glass, s2):
    """Interface by interface: the ray u from the origin enters the front face n.x + d = 0
    (the origin on its positive side), refracts, reflects at the back face thickness_m behind,
    leaves, and runs s2 metres on to the real hit. Returns (measured virtual point, real hit):
    the sensor measures the optical path, air + n_g x the path in the glass, along u."""
    s1 = -d / n.dot(u)
    front = s1 * u
    cos_i = -n.dot(u)
    eta = 1.0 / glass.refractive_index
    cos_t = np.sqrt(1.0 - eta * eta * (1.0 - cos_i * cos_i))
    t_dir = eta * u + (eta * cos_i - cos_t) * n
    inside = glass.thickness_m / cos_t
    back = front + inside * t_dir
    t_back = t_dir - 2.0 * t_dir.dot(n) * n
    exit_point = back + inside * t_back
    u_out = u - 2.0 * u.dot(n) * n  # leaves as a first-surface reflection would
    real = exit_point + s2 * u_out
    measured = (s1 + 2.0 * glass.group_index * inside + s2) * u
    return measured, real


def test_second_surface_correction_matches_a_trace():
    rng = np.random.default_rng(5)
    glass = mc.MirrorGlass(0.004, 1.52, 1.53)
    assert glass.enabled and not mc.MirrorGlass().enabled
    # EN 572-2's +-0.2 mm for 4 mm float glass, read as a uniform band; 0 = measured.
    assert glass.thickness_std_m == pytest.approx(0.0002 / np.sqrt(3))
    assert mc.MirrorGlass(0.004, 1.52, 1.53, 0.0).thickness_std_m == 0.0
    for _ in range(200):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = rng.uniform(0.3, 2.0)
        # A ray toward the face, up to 80 deg of incidence.
        while True:
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            if -n.dot(u) > np.cos(np.deg2rad(80.0)):
                break
        measured, real = _trace_second_surface(u, n, d, glass, rng.uniform(0.2, 2.0))
        H = mc.reflection_matrix(mc.Plane(n, d))
        corrected = mc.correct_second_surface(measured[None, :], n, glass)[0]
        np.testing.assert_allclose(H[:3, :3] @ corrected + H[:3, 3], real, atol=1e-9)
        np.testing.assert_allclose(corrected - measured,
                                   mc.second_surface_offset(u, -n, glass), atol=1e-12)
    # A first-surface glass changes nothing; bad input names its field.
    P = rng.normal(size=(10, 3))
    np.testing.assert_array_equal(mc.correct_second_surface(P, [0, 0, 1], mc.MirrorGlass()), P)
    with pytest.raises(mc.InputError) as e:
        mc.MirrorGlass(0.004, 0.5)
    assert e.value.field == "refractive_index"
    with pytest.raises(mc.InputError) as e:
        mc.correct_second_surface(P, [0, 0, 0], glass)
    assert e.value.field == "normal"
