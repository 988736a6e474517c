"""Calibration from a simulated capture against the simulator's truth, options, the
calibration file, and applying a calibration."""
import numpy as np
import pytest

import mirrorcal as mc
from conftest import TRUE_ROT_H_DEG


def test_options_keywords_nested_and_validation():
    o = mc.CalibrationOptions(method="rigid", threads=1, nls={"huber_m": 0.003})
    assert (o.method, o.threads, o.nls.huber_m) == ("rigid", 1, 0.003)
    assert o.dense.anchor == "quadric"
    assert (o.dense.weight_range_exponent, o.dense.weight_direct_share) == (None, 0.25)
    assert (o.dense.surface_fit, o.dense.jacobian_half_bins) == ("inverse-depth", 4)
    assert o.misfit.max_free_space_in_front_percent == 1.0
    with pytest.raises(mc.InputError) as e:
        mc.CalibrationOptions(dense={"surface_fit": "magic"})
    assert e.value.field == "dense.surface_fit"
    assert o.validate() == ""
    o.nls.huber_m = 0.002  # nested options are live references
    assert o.to_dict()["nls"]["huber_m"] == 0.002
    assert o.copy() == o and o.copy() is not o
    with pytest.raises(TypeError, match="unknown option 'huber'"):
        mc.CalibrationOptions(nls={"huber": 1.0})
    with pytest.raises(mc.InputError) as e:
        mc.CalibrationOptions(method="magic")
    assert e.value.field == "method"
    # Keyword arguments of calibrate() override single fields of a given options object.
    base = mc.CalibrationOptions(nls={"min_gate_m": 0.01})
    merged = mc._options(base, {"nls": {"huber_m": 0.005}, "seed": 7}, mc.CalibrationOptions)
    assert (merged.nls.min_gate_m, merged.nls.huber_m, merged.seed) == (0.01, 0.005, 7)
    assert base.nls.huber_m == mc.NlsOptions().huber_m  # the given object is not changed
    o.nls.huber_m = -1.0
    assert o.validate().startswith("nls.huber_m:")


def test_invalid_options_and_problem_raise_with_field(simulated):
    problem = mc.make_problem(simulated.cell, simulated.capture)
    with pytest.raises(mc.InputError) as e:
        mc.calibrate(problem, nls={"huber_m": -1.0})
    assert (e.value.file, e.value.field) == ("<options>", "nls.huber_m")
    cell = mc.default_cell()
    with pytest.raises(mc.InputError) as e:
        mc.calibrate_arrays(np.zeros((10, 3)), [(0.5, np.zeros((10, 3)))], cell.nominal_mirror(0),
                            0.06, float("nan"))
    assert e.value.field == "floor_z_base_m"


def test_calibrated_mirror_matches_the_truth(simulated, calibrated):
    s = calibrated
    assert s.success, s.failure_reason
    assert s.termination in ("converged", "max_iterations")
    nominal = simulated.cell.nominal_mirror(0).plane
    before = mc.mirror_error(nominal, simulated.true_plane)
    after = mc.mirror_error(s.plane, simulated.true_plane)
    # The nominal mirror is 1 deg / 10 mm off; at a 16th of the pixels the estimate is within
    # 0.25 deg and 5 mm (measured: 0.09 deg, 2.1 mm), and r within 1 mm of the true 60 mm.
    # (E = H_est^-1 H_true of two mirrors turned by a is a rotation by 2a.)
    assert np.rad2deg(before.normal_angle_rad) == pytest.approx(TRUE_ROT_H_DEG, abs=1e-6)
    assert after.rotation_deg < 0.25
    assert after.translation_mm < 5.0
    assert abs(s.tilt_radius_m - simulated.true_radius_m) < 1e-3
    np.testing.assert_allclose(s.H_real_virtual, mc.reflection_matrix(s.plane), atol=1e-12)
    # Uncertainty: a symmetric positive semi-definite covariance whose normal block gives the
    # reported standard deviation; costs fell.
    C = s.covariance_tangent
    np.testing.assert_allclose(C, C.T, atol=1e-18)
    assert np.linalg.eigvalsh(C).min() > -1e-15
    assert s.normal_std_rad == pytest.approx(np.sqrt(C[0, 0] + C[1, 1]), rel=1e-6)
    assert 0 < s.normal_std_rad < np.deg2rad(0.1)
    assert 0 < s.offset_std_m < 1e-3
    assert s.final_cost <= s.initial_cost
    assert s.points.virtual_selected > 0 and s.inliers > 0
    d = s.to_dict()
    assert d["plane"]["d"] == s.plane.d and d["covariance"].shape == (5, 5)


def test_calibrate_from_arrays_equals_calibrate_from_capture(simulated, calibrated):
    p = mc.make_problem(simulated.cell, simulated.capture)
    scans = [(t.tilt_rad, t.points_tilted) for t in p.reflection_scans]
    messages = []
    mc.set_log_sink(lambda level, msg: messages.append((level, msg)))
    try:
        s = mc.calibrate_arrays(p.direct_points_base, scans, p.nominal_mirror, p.nominal_tilt,
                                p.floor_z_base_m, p.height_threshold_m)
    finally:
        mc.set_log_sink(None)
    assert s.success
    # The default cell's quadratic sensor: stage 7 weighted with p = 2 both ways.
    assert p.range_noise_exponent == 2.0
    assert s.weight_range_exponent == calibrated.weight_range_exponent == 2.0
    # The library's log reached Python (stage timings at debug level, from worker threads too).
    assert messages and {lvl for lvl, _ in messages} <= {"debug", "info", "warning", "error"}
    np.testing.assert_allclose(s.plane.n, calibrated.plane.n, atol=1e-12)
    assert s.plane.d == pytest.approx(calibrated.plane.d, abs=1e-12)


def test_calibration_file_round_trip(calibrated, tmp_path):
    path = tmp_path / "calibration.yaml"
    mc.save_calibration(calibrated, str(path), cell="<default>")
    c = mc.load_calibration(str(path))
    np.testing.assert_allclose(c.plane.n, calibrated.plane.n, atol=1e-12)
    assert c.plane.d == pytest.approx(calibrated.plane.d, abs=1e-12)
    assert c.tilt_radius_m == pytest.approx(calibrated.tilt_radius_m, abs=1e-12)
    np.testing.assert_allclose(c.H_real_virtual, calibrated.H_real_virtual, atol=1e-12)
    assert c.method == "constrained"
    assert '"success": true' in calibrated.to_json().replace(" ", "").replace('":t', '": t')


def test_calibration_file_errors_carry_file_and_field(calibrated, tmp_path):
    path = tmp_path / "calibration.yaml"
    mc.save_calibration(calibrated, str(path))
    text = path.read_text()
    # Truncated at a line boundary: the last key is missing.
    cut = tmp_path / "cut.yaml"
    cut.write_text("\n".join(text.splitlines()[:-3]) + "\n")
    with pytest.raises(mc.InputError) as e:
        mc.load_calibration(str(cut))
    assert e.value.file == str(cut) and e.value.field
    wrong = tmp_path / "schema.yaml"
    wrong.write_text(text.replace("mirrorcal-calibration", "something-else", 1))
    with pytest.raises(mc.InputError) as e:
        mc.load_calibration(str(wrong))
    assert e.value.file == str(wrong) and "schema" in e.value.field
    with pytest.raises(mc.InputError) as e:
        mc.save_calibration(calibrated, str(tmp_path / "no_such_dir" / "c.yaml"))
    assert e.value.file.endswith("c.yaml")


def test_apply_calibration_matches_the_model_and_the_truth(simulated, calibrated, tmp_path):
    path = tmp_path / "calibration.yaml"
    mc.save_calibration(calibrated, str(path))
    c = mc.load_calibration(str(path))
    cap = simulated.capture
    k = 1  # a reflection scan
    scan, truth = cap[k], cap.truth[k]
    virtual = scan.points[(truth.via_mirror == 1) & np.isfinite(scan.points[:, 0])]
    assert len(virtual) > 1000
    theta = scan.tilt_rad
    # real = H_m H_S(theta, r) x_virtual, the paper's Sec. III-C.
    T = mc.reflection_matrix(c.plane) @ mc.tilt_transform(theta, c.tilt_radius_m)
    expected = virtual @ T[:3, :3].T + T[:3, 3]
    real = mc.apply_calibration(c, virtual, theta)
    np.testing.assert_allclose(real, expected, atol=1e-12)
    np.testing.assert_allclose(c.T_base_virtual(theta), T, atol=1e-12)
    assert np.linalg.det(c.T_base_virtual(theta)) == pytest.approx(-1.0, abs=1e-9)
    assert np.linalg.det(c.T_base_tilted(theta)) == pytest.approx(1.0, abs=1e-9)
    # The summary applies the same way.
    np.testing.assert_allclose(mc.apply_calibration(calibrated, virtual, theta), real, atol=1e-9)
    # Against the simulator's truth (true mirror, true tilt unit): within the calibration's
    # error at the working area (a few mm).
    true_base = mc.points_to_base(scan, truth, mc.Simulator(simulated.cell).true_tilt,
                                  [simulated.true_plane])
    true_virtual = true_base[(truth.via_mirror == 1) & np.isfinite(scan.points[:, 0])]
    dist = np.linalg.norm(real - true_virtual, axis=1)
    assert np.median(dist) < 5e-3
    # With the nominal mirror the same points are centimetres off.
    nominal = simulated.cell.nominal_mirror(0).plane
    Tn = mc.reflection_matrix(nominal) @ mc.tilt_transform(theta, c.tilt_radius_m)
    assert np.median(np.linalg.norm(virtual @ Tn[:3, :3].T + Tn[:3, 3] - true_virtual, axis=1)) > 2e-2
    # In place: no new array.
    buf = virtual.copy()
    out = mc.apply_calibration(c, buf, theta, out=buf)
    assert np.shares_memory(out, buf)
    np.testing.assert_allclose(buf, expected, atol=1e-12)
    # Points seen directly at the tilt: H_S only.
    np.testing.assert_allclose(mc.apply_calibration(c, virtual, theta, via_mirror=False),
                               virtual @ mc.tilt_transform(theta, c.tilt_radius_m)[:3, :3].T
                               + mc.tilt_transform(theta, c.tilt_radius_m)[:3, 3], atol=1e-12)


def test_numerical_failure_is_a_summary_not_an_exception(simulated, tmp_path):
    p = mc.make_problem(simulated.cell, simulated.capture)
    # A "reflection scan" of random points: nothing is seen through the mirror.
    junk = np.random.default_rng(0).uniform([-1, -1, 1], [1, 1, 3], size=(5000, 3))
    s = mc.calibrate_arrays(p.direct_points_base, [(p.reflection_scans[0].tilt_rad, junk)],
                            p.nominal_mirror, p.nominal_tilt, p.floor_z_base_m)
    assert not s.success and not s.converged
    assert s.termination == "no_overlap" and s.failure_reason
    assert '"success": false' in s.to_json()
    d = s.to_dict()
    assert d["success"] is False and d["termination"] == "no_overlap"
    assert d["points"]["virtual_selected"] == 0
    with pytest.raises(mc.InputError) as e:
        mc.save_calibration(s, str(tmp_path / "c.yaml"))
    assert (e.value.file, e.value.field) == ("<summary>", "success")
    assert not (tmp_path / "c.yaml").exists()
    with pytest.raises(mc.InputError):
        mc.apply_calibration(s, junk, 0.3)


def test_apply_calibration_corrects_for_the_calibrations_glass(calibrated, tmp_path):
    yaml = pytest.importorskip("yaml")
    path = tmp_path / "first_surface.yaml"
    mc.save_calibration(calibrated, str(path))
    doc = yaml.safe_load(path.read_text())
    doc["mirror"]["glass"] = {"thickness_mm": 4.0, "refractive_index": 1.52, "group_index": 1.53}
    glass_path = tmp_path / "glass.yaml"
    glass_path.write_text(yaml.safe_dump(doc))
    plain, glassy = mc.load_calibration(str(path)), mc.load_calibration(str(glass_path))
    assert not plain.mirror_glass.enabled
    assert glassy.mirror_glass.thickness_m == pytest.approx(0.004)
    rng = np.random.default_rng(9)
    P = rng.normal(size=(500, 3)) * 0.3 + [0.0, 0.0, 2.0]
    tilt = np.deg2rad(40.0)
    # Through the mirror: corrected in S(theta) at the plane's normal rotated into it, then H_m H_S.
    R = glassy.T_base_tilted(tilt)[:3, :3]
    expected = mc.transform_points(glassy.T_base_virtual(tilt),
                                   mc.correct_second_surface(P, R.T @ glassy.plane.n, glassy.mirror_glass))
    np.testing.assert_allclose(mc.apply_calibration(glassy, P, tilt), expected, atol=1e-12)
    # The glass moves them by millimetres; seen directly, nothing changes.
    shift = np.linalg.norm(mc.apply_calibration(glassy, P, tilt) - mc.apply_calibration(plain, P, tilt), axis=1)
    assert shift.min() > 5e-3 and shift.max() < 2e-2
    np.testing.assert_array_equal(mc.apply_calibration(glassy, P, tilt, via_mirror=False),
                                  mc.apply_calibration(plain, P, tilt, via_mirror=False))
