"""FastAPI service: sample, edit and evaluate controls; runs; health."""

__version__ = "1.0.0"
