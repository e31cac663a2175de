"""FastAPI's TestClient, imported without Starlette's notice that it prefers httpx2 to httpx (both work)."""

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient` is deprecated")
    from fastapi.testclient import TestClient

__all__ = ["TestClient"]
