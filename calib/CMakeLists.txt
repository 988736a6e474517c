# mirrorcal::calib — added by the calibration issue
