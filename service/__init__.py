"""demcal's HTTP API (FastAPI)."""
