"""Stopy's service layer: FastAPI app, settings, library registry and the `stopy` command line."""
