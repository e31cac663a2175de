"""Labellers' corrections: taken back in the tools' formats, stored per frame, used by calibration and training."""
