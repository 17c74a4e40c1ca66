"""Alembic migrations of the run store (script location for ``coordinator.store.db``)."""
