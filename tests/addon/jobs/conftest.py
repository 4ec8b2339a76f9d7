"""Fixtures of the command-line tests: a run's folder and its private temporary directory."""

import pytest


@pytest.fixture
def work(tmp_path):
    """(folder to run in, private temporary directory that must stay empty)."""
    run, tmp = tmp_path / "work", tmp_path / "tmp"
    run.mkdir()
    tmp.mkdir()
    yield run, tmp
    assert sorted(p.name for p in tmp.iterdir()) == []          # nothing left in the temporary directory
