"""Tests of server/corrections."""
