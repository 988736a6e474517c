"""mirrorcal: calibrate the mirror of a mirror-assisted depth-sensing cell, from Python.

The C++ core (the compiled ``mirrorcal._mirrorcal``) with numpy in and out; see docs/python.md.
Units are SI (metres, radians) unless a name says otherwise (``*_deg``, ``*_mm``). Point sets
are (N, 3) float64 arrays; frames as in docs/conventions.md (B = the sensor at zero tilt,
S(theta) = the tilted sensor).

    import mirrorcal as mc
    cell = mc.load_cell("cell.yaml")
    summary = mc.calibrate_capture(cell, "capture_dir")
    real = mc.apply_calibration(summary, virtual_points, tilt_rad)

Errors on bad input raise :class:`InputError` (a ValueError) with ``.file`` and ``.field``.
"""
import atexit as _atexit

from . import _mirrorcal
from ._mirrorcal import *  # noqa: F401,F403
from ._mirrorcal import (  # noqa: F401  (re-exported explicitly for readers and linters)
    Calibration, CalibrationOptions, CalibrationProblem, CalibrationSummary, Capture, Cell,
    InputError, LogicError, MirrorDisplacement, Plane, RenderOptions, Scan, ScanTruth,
    Simulator, StudyOptions, StudyResult, apply_calibration, default_cell, load_calibration,
    load_capture, load_cell, make_problem, read_study, run_study, save_calibration, save_capture,
    set_log_sink, simulate_calibration, transform_points)
from .studies import load_study_csv, mirror_angle_study  # noqa: F401

__version__ = _mirrorcal.__version__

# The log sink holds a Python callable inside the C++ library: release it while the
# interpreter can still run Python code.
_atexit.register(_mirrorcal.set_log_sink, None)


def _options(options, kwargs, cls):
    """A copy of `options` (or defaults) with the keyword arguments set (nested as dicts)."""
    if options is None:
        out = cls()
    elif isinstance(options, dict):
        out = cls(**options)
    elif isinstance(options, cls):
        out = options.copy()
    else:
        raise TypeError(f"options must be a {cls.__name__} or a dict, not {type(options).__name__}")
    _set_fields(out, kwargs)
    return out


def _set_fields(obj, kwargs):
    """Sets fields by name on an options object; a dict sets the fields of a nested options
    object and leaves its other fields as they are."""
    for key, value in kwargs.items():
        if key not in type(obj)._fields:
            raise TypeError(f"{type(obj).__name__}: unknown option '{key}' "
                            f"(fields: {', '.join(type(obj)._fields)})")
        current = getattr(obj, key)
        if isinstance(value, dict) and hasattr(current, "_fields"):
            _set_fields(current, value)  # nested options are returned by reference
        else:
            setattr(obj, key, value)


def calibrate(problem, options=None, **kwargs):
    """Calibrates the mirror plane and tilt radius from a :class:`CalibrationProblem`.

    ``options``: a :class:`CalibrationOptions` or a dict; keyword arguments override its
    fields, nested ones as dicts: ``calibrate(p, method="rigid", nls={"huber_m": 0.003})``.
    Returns a :class:`CalibrationSummary` (``success``, ``termination``, ``plane``,
    ``H_real_virtual``, ``tilt_radius_m``, ``covariance``, ``normal_std_rad`` ...): numerical
    failure is a summary with ``success == False``, never an exception; invalid options or
    problems raise :class:`InputError`.
    """
    return _mirrorcal._calibrate(problem, _options(options, kwargs, CalibrationOptions))


def calibrate_arrays(direct_points_base, reflection_scans, nominal_mirror, nominal_tilt,
                     floor_z_base_m, height_threshold_m=float("nan"), options=None, **kwargs):
    """Calibrates from arrays: the direct scan (N, 3) in B, ``reflection_scans`` as a list of
    ``(tilt_rad, points (M, 3) in S(tilt))``, the nominal :class:`MirrorRectangle`, the nominal
    tilt unit (a :class:`TiltUnitModel` or the radius r in m) and the floor z_B (m). Each array
    is copied once into the problem. Options as in :func:`calibrate`."""
    problem = CalibrationProblem(direct_points_base, reflection_scans, nominal_mirror,
                                 nominal_tilt, floor_z_base_m, height_threshold_m)
    return calibrate(problem, options, **kwargs)


def calibrate_capture(cell, captures, mirror_index=0, sensor_id="main", options=None, **kwargs):
    """Calibrates from captures (:class:`Capture` objects or capture directories, one or a
    list) taken in ``cell`` (a :class:`Cell` or a cell-file path), as ``mirrorcal calibrate``
    does. Options as in :func:`calibrate`."""
    import os
    if isinstance(cell, (str, os.PathLike)):
        cell = load_cell(os.fspath(cell))
    problem = make_problem(cell, captures, mirror_index, sensor_id)
    return calibrate(problem, options, **kwargs)


def _to_plain(value):
    """A bound mirrorcal object as a dict of its properties (recursively), lists item-wise."""
    if isinstance(value, (list, tuple)):
        return [_to_plain(v) for v in value]
    if type(value).__module__ != _mirrorcal.__name__:
        return value
    if hasattr(value, "_fields"):
        return value.to_dict()
    cls = type(value)
    return {name: _to_plain(getattr(value, name)) for name in dir(cls)
            if not name.startswith("_") and isinstance(getattr(cls, name), property)}


def _summary_to_dict(self):
    """Every field by name: numbers, strings, numpy arrays; the plane as {"n", "d"}, the
    point counts and the model check as dicts."""
    return _to_plain(self)


CalibrationSummary.to_dict = _summary_to_dict
Calibration.to_dict = _summary_to_dict


def _accept_paths(fn):
    """Wraps a binding so that pathlib.Path (any os.PathLike) works wherever it takes a path
    string, in lists too (``captures=[Path(...)]``)."""
    import functools
    import os

    def conv(v):
        if isinstance(v, os.PathLike):
            return os.fspath(v)
        if isinstance(v, list) and any(isinstance(x, os.PathLike) for x in v):
            return [os.fspath(x) if isinstance(x, os.PathLike) else x for x in v]
        return v

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        return fn(*[conv(a) for a in args], **{k: conv(v) for k, v in kwargs.items()})
    return wrapper


for _name in ("load_capture", "save_capture", "hash_capture", "read_cloud", "write_pcd",
              "load_cell", "save_cell", "load_calibration", "save_calibration", "read_study"):
    globals()[_name] = _accept_paths(getattr(_mirrorcal, _name))
StudyResult.write = _accept_paths(_mirrorcal.StudyResult.write)
del _name
