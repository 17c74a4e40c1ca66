"""Fixtures of the deploy tests: schema validators built once per session."""

from __future__ import annotations

import jsonschema
import pytest
from deploy_helpers import crd_validators, launcher_validator


@pytest.fixture(scope="session")
def crd() -> dict[str, jsonschema.Draft202012Validator]:
    """``{"RayCluster": validator, "RayJob": validator}`` at the pinned KubeRay."""
    return crd_validators()


@pytest.fixture(scope="session")
def launcher() -> jsonschema.Draft7Validator:
    """The Ray cluster launcher schema of the installed ray."""
    return launcher_validator()
