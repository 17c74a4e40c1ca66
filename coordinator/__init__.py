"""Runs an optimization: iteration loop, dispatch, SQLite store, checkpoints, CLI."""
