"""Calibrations: T* found for a surgery, versioned, with the labels it drew. Routes come with the jobs slice."""
