"""The studies' results as numpy arrays: run a small study from Python, or load a study CSV."""
import csv as _csv

import numpy as _np

from . import _mirrorcal


def mirror_angle_study(angles_deg, cell=None, poses=("pose1",), methods=("constrained",), runs=1,
                       decimation=4, seed=1, progress=None, **kwargs):
    """Runs the mirror-angle study (docs/studies.md): the calibration error against the true
    mirror rotation about its horizontal axis. ``poses``: names as in ``mirrorcal study``
    ("pose1".."poseN" random poses, "alg1", "nlopt-points", "nlopt-info"); other
    :class:`StudyOptions` fields as keyword arguments. Returns the :class:`StudyResult`: its
    ``records()`` and ``summary()`` are dicts of numpy arrays."""
    cell = cell if cell is not None else _mirrorcal.default_cell()
    poses = list(poses)
    random = [p for p in poses if p.startswith("pose")]
    options = _mirrorcal.StudyOptions(
        kind="mirror-angle", angles_deg=[float(a) for a in angles_deg], poses=poses,
        methods=list(methods), runs=runs, decimation=decimation, seed=seed,
        random_poses=max([int(p[4:]) for p in random if p[4:].isdigit()] or [0]), **kwargs)
    return _mirrorcal.run_study(cell, options, progress)


def _input_error(path, field, message):
    """An InputError as the C++ library raises it: message, .file and .field."""
    err = _mirrorcal.InputError(f"{path}: field '{field}': {message}")
    err.file, err.field = str(path), field
    return err


def _column(values):
    low = [v.strip().lower() for v in values]
    if low and all(v in ("true", "false") for v in low):
        return _np.array([v == "true" for v in low], dtype=bool)
    try:
        ints = [int(v) for v in values]
        if all(-(2**63) <= i < 2**63 for i in ints):
            return _np.array(ints, dtype=_np.int64)
        return _np.array(ints, dtype=_np.uint64)
    except ValueError:
        pass
    try:
        return _np.array([float(v) if v.strip() else _np.nan for v in values], dtype=float)
    except ValueError:
        return _np.array(values, dtype=str)


def load_study_csv(path):
    """Reads a study CSV (results.csv, summary.csv, poses.csv, timings.csv) into a dict of
    column name -> numpy array: booleans ("true"/"false") as bool, integers as int64 (uint64
    for seeds), other numbers as float ("nan" and empty cells as NaN), the rest as str. For the
    checked reader of a whole study directory use :func:`read_study`."""
    with open(path, newline="") as f:
        rows = list(_csv.reader(f))
    if not rows:
        raise _input_error(path, "header", "empty file")
    header, body = rows[0], rows[1:]
    for i, row in enumerate(body, start=1):
        if len(row) != len(header):
            raise _input_error(path, f"row {i}", f"{len(row)} cells, the header has {len(header)}")
    return {name: _column([row[j] for row in body]) for j, name in enumerate(header)}
