"""The simulator (cell, render, truth) and the studies' results as arrays."""
import numpy as np
import pytest

import mirrorcal as mc


def test_render_direct_scan_sees_the_floor():
    cell = mc.default_cell()
    sim = mc.Simulator(cell)
    r = sim.render(0.0, mc.RenderOptions(decimation=8))
    scan, truth = r.scan, r.truth
    assert scan.points.shape == (scan.width * scan.height, 3) and scan.height > 1
    assert len(truth.label) == len(scan)
    assert truth.via_mirror.sum() == 0  # the mirror is outside the zero-tilt view
    base = mc.points_to_base(scan, truth, sim.true_tilt, [m.plane for m in sim.true_mirrors])
    floor = base[truth.label == 0]
    assert len(floor) > 1000
    # The floor is z_B = sensor height (2.1 m), within a few sigma of 1 mm range noise.
    z = -cell.floor_plane.d / cell.floor_plane.n[2]
    assert np.median(floor[:, 2]) == pytest.approx(z, abs=1e-3)


def test_render_through_the_mirror_and_true_state():
    cell = mc.default_cell()
    state = mc.SceneState.from_cell(cell)
    d = mc.MirrorDisplacement(rot_horizontal_rad=np.deg2rad(2.0))
    state.mirror_displacements = [d]
    sim = mc.Simulator(cell, state)
    tilts = mc.auto_reflection_tilts(cell, state)
    cap = sim.render_capture([0.0] + tilts, mc.RenderOptions(decimation=8))
    assert len(cap) == 1 + len(tilts) and len(cap.truth) == len(cap)
    assert cap.truth[1].via_mirror.sum() > 1000
    nominal = cell.nominal_mirror(0).plane
    err = mc.mirror_error(nominal, sim.true_mirrors[0].plane)
    # The normal turned by 2 deg; E = H_nominal^-1 H_true, the product of the two
    # reflections, is a rotation by twice that.
    assert np.rad2deg(err.normal_angle_rad) == pytest.approx(2.0, abs=1e-6)
    assert err.rotation_deg == pytest.approx(4.0, abs=1e-6)


def test_mirror_angle_study_as_arrays(tmp_path):
    res = mc.mirror_angle_study([0.0, 2.0], runs=1, decimation=4)
    rec = res.records()
    assert len(res) == 2 and res.planned_runs == 2
    np.testing.assert_array_equal(rec["mirror_deg"], [0.0, 2.0])
    assert rec["rotation_deg"].dtype == np.float64 and rec["success"].dtype == bool
    assert rec["success"].all() and rec["converged"].all()
    assert (rec["rotation_deg"] < 0.5).all() and (rec["translation_mm"] < 10).all()
    summ = res.summary()
    np.testing.assert_array_equal(summ["runs"], [1, 1])
    # Written and read back (checked reader), and as plain CSV arrays.
    res.write(str(tmp_path / "study"))
    back = mc.read_study(str(tmp_path / "study")).records()
    np.testing.assert_allclose(back["rotation_deg"], rec["rotation_deg"], rtol=1e-6)
    csv = mc.load_study_csv(str(tmp_path / "study" / "results.csv"))
    np.testing.assert_allclose(csv["rotation_deg"], rec["rotation_deg"], rtol=1e-5)
    np.testing.assert_array_equal(csv["success"], rec["success"])
    assert csv["capture_seed"].dtype.kind in "iu"
    np.testing.assert_array_equal(csv["capture_seed"].astype(np.uint64), rec["capture_seed"])
    with pytest.raises(mc.InputError) as e:
        mc.read_study(str(tmp_path / "missing"))
    assert e.value.file


def test_load_study_csv_errors(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("a,b\n1,2\n3\n")
    with pytest.raises(mc.InputError) as e:
        mc.load_study_csv(str(p))
    assert (e.value.file, e.value.field) == (str(p), "row 2")
