"""The SSTS web service (FastAPI) around the engine."""
