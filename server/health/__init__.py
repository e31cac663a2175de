"""Liveness and readiness probes, open without a token."""
