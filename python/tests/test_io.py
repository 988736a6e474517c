"""Captures, clouds and cell files: loading, saving, round trips, zero-copy views, errors."""
import shutil

import numpy as np
import pytest

import mirrorcal as mc


def test_load_sample_capture(sample_capture_dir):
    cap = mc.load_capture(str(sample_capture_dir))
    assert len(cap) == 3 and cap.cell_name == "sample_cell"
    # Degrees in the file, radians in memory.
    np.testing.assert_allclose([s.tilt_rad for s in cap.scans],
                               np.deg2rad([0.0, 35.0, -20.0]), atol=1e-12)
    s0 = cap[0]
    assert (s0.width, s0.height, s0.sensor_id) == (32, 24, "ensenso_n35")
    assert s0.points.shape == (32 * 24, 3) and s0.points.dtype == np.float64
    np.testing.assert_allclose(s0.robots[0].joints_rad, np.deg2rad([0, -90, 90, -90, -90, 0]))
    assert len(cap.truth) == 0  # truth only on request
    cap = mc.load_capture(str(sample_capture_dir), load_truth=True)
    assert len(cap.truth) == 3
    t = cap.truth[1]
    assert t.label.dtype == np.int32 and t.via_mirror.dtype == np.uint8
    assert len(t.label) == len(t.via_mirror) == len(t.mirror_index) == len(cap[1])


def test_scan_points_are_views_of_the_scan(sample_capture_dir):
    cap = mc.load_capture(str(sample_capture_dir), load_truth=True)
    a = cap.scans[1].points
    b = cap[1].points
    assert np.shares_memory(a, b)  # both views of the scan's own memory, no copy
    assert not a.flags.owndata
    finite = np.flatnonzero(np.isfinite(a[:, 0]))[0]
    a[finite, 0] = 12.5  # writing through the view changes the scan
    assert cap[1].points[finite, 0] == 12.5
    assert np.shares_memory(cap.truth[1].label, cap.truth[1].label)
    # Assigning copies the array in; a new point count makes the scan unorganised.
    pts = np.zeros((10, 3))
    cap[0].points = pts
    assert not np.shares_memory(cap[0].points, pts)
    assert (cap[0].width, cap[0].height) == (10, 1)


def test_views_keep_their_owner_alive(sample_capture_dir):
    pts = mc.load_capture(str(sample_capture_dir))[2].points  # the capture is gone ...
    assert np.isfinite(pts).any() and pts.shape == (768, 3)   # ... its memory is not


def test_capture_round_trip_float64_is_exact(sample_capture_dir, tmp_path):
    cap = mc.load_capture(str(sample_capture_dir), load_truth=True)
    out = tmp_path / "copy"
    mc.save_capture(cap, out, precision="float64")  # pathlib paths work as strings do
    back = mc.load_capture(out, load_truth=True)
    assert len(back) == len(cap)
    for a, b in zip(cap.scans, back.scans):
        np.testing.assert_array_equal(a.points, b.points)  # NaN == NaN here
        assert (a.width, a.height, a.sensor_id) == (b.width, b.height, b.sensor_id)
        assert abs(a.tilt_rad - b.tilt_rad) < 1e-12
    for a, b in zip(cap.truth, back.truth):
        np.testing.assert_array_equal(a.label, b.label)
        np.testing.assert_array_equal(a.via_mirror, b.via_mirror)
    assert mc.hash_capture(str(out)).startswith("fnv1a64:")
    # An existing capture is never replaced without overwrite=True.
    with pytest.raises(mc.InputError) as e:
        mc.save_capture(cap, str(out))
    assert e.value.file is not None and e.value.field is not None


def test_capture_built_in_python_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.uniform([-1, -1, 1.5], [1, 1, 2.5], size=(200, 3))
    cap = mc.Capture([mc.Scan(pts, tilt_rad=0.0), mc.Scan(pts[:100] + 0.1, tilt_rad=0.4)],
                     cell_name="py")
    mc.save_capture(cap, str(tmp_path / "c"), precision="float64")
    back = mc.load_capture(str(tmp_path / "c"))
    np.testing.assert_array_equal(back[0].points, pts)
    np.testing.assert_array_equal(back[1].points, pts[:100] + 0.1)
    assert back[1].tilt_rad == pytest.approx(0.4, abs=1e-12)


def test_read_and_write_clouds(sample_capture_dir, tmp_path):
    pts, w, h = mc.read_cloud(str(sample_capture_dir / "scan_002.ply"))
    assert pts.shape == (w * h, 3) and (w, h) == (768, 1)
    assert not pts.flags.owndata and pts.flags.writeable  # owned by the C++ matrix, not copied
    mc.write_pcd(str(tmp_path / "x.pcd"), pts, precision="float64")
    back, w2, h2 = mc.read_cloud(str(tmp_path / "x.pcd"))
    np.testing.assert_array_equal(back, pts)
    assert (w2, h2) == (w, h)


def test_capture_errors_carry_file_and_field(sample_capture_dir, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(sample_capture_dir, bad)
    manifest = bad / "capture.yaml"
    manifest.write_text(manifest.read_text().replace("tilt_deg: 35.0", "tilt_deg: abc", 1))
    with pytest.raises(mc.InputError) as e:
        mc.load_capture(str(bad))
    assert isinstance(e.value, ValueError)
    assert e.value.file == str(manifest)
    assert e.value.field == "scans[1].tilt_deg"
    assert "abc" in str(e.value)
    with pytest.raises(mc.InputError) as e:
        mc.load_capture(str(tmp_path / "missing"))
    assert e.value.file.endswith("capture.yaml")
    # Arrays of the wrong shape name the argument.
    with pytest.raises(mc.InputError) as e:
        mc.Scan(np.zeros((4, 2)))
    assert (e.value.file, e.value.field) == ("<array>", "points")


def test_cell_files(tmp_path):
    cell = mc.default_cell()
    assert cell.num_mirrors >= 1 and cell.height_threshold_m > 0
    floor = cell.floor_plane
    np.testing.assert_allclose(floor.n, [0, 0, -1])
    path = tmp_path / "cell.yaml"
    mc.save_cell(cell, str(path))
    back = mc.load_cell(str(path))
    assert back.to_yaml() == cell.to_yaml()
    m = back.nominal_mirror(0)
    assert abs(np.linalg.norm(m.normal) - 1) < 1e-12
    with pytest.raises(mc.InputError) as e:
        mc.parse_cell(cell.to_yaml() + "\nbogus_key: 1\n", "mine.yaml")
    assert (e.value.file, e.value.field) == ("mine.yaml", "bogus_key")
    with pytest.raises(mc.InputError) as e:
        mc.load_cell(str(tmp_path / "nope.yaml"))
    assert e.value.file == str(tmp_path / "nope.yaml")


def test_cell_mirror_glass():
    yaml = pytest.importorskip("yaml")
    cell = mc.default_cell()
    assert not cell.mirror_glass(0).enabled
    doc = yaml.safe_load(cell.to_yaml())
    doc["mirrors"][0]["glass"] = {"thickness_mm": 4, "refractive_index": 1.52, "group_index": 1.53}
    g = mc.parse_cell(yaml.safe_dump(doc), "glass.yaml").mirror_glass(0)
    assert (g.thickness_m, g.refractive_index, g.group_index) == pytest.approx((0.004, 1.52, 1.53))
    with pytest.raises(mc.InputError) as e:
        cell.mirror_glass(cell.num_mirrors)
    assert e.value.field == "mirrors"
