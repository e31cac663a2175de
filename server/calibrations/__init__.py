"""Calibrations: T* found for a surgery, versioned, with the labels it drew (made by calibrate jobs)."""
