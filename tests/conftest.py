"""Session-wide fixtures shared by every test package."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The five FMUs, built once per test session into a temporary folder.

    Returns a dict FMU name -> path of the ``.fmu`` (``Robot3Dof``, ``SineSource``,
    ``PidController``, ``LndController``, ``NdlcController``).
    """
    from fmus.builder import build_all

    return build_all(tmp_path_factory.mktemp("fmus"))
