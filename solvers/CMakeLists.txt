# mirrorcal::solvers — added by the calibration issue
