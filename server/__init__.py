"""The SSTS web service (FastAPI) around the engine; built in issue 4."""
