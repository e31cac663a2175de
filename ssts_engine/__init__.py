"""SSTS engine: kinematics, rendering, label-free hand-eye calibration (pure: no HTTP, no database)."""
