"""FastAPI service: sample, edit and evaluate controls; runs; health."""
