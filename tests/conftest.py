"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

from decm_mj.ccm.metric import load_metric


@pytest.fixture(scope="session")
def metric():
    """The shipped contraction metric (a module may override it with its own)."""
    return load_metric()
