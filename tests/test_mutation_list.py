"""The mutation list stays applicable: a change that edits a line a mutant names is caught
by the test command, not only by the mutation run after it."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
MUTANTS = tomllib.loads((ROOT / "tests" / "mutation" / "mutants.toml").read_text())["mutant"]


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m["id"] for m in MUTANTS])
def test_each_mutant_applies_once_and_names_real_tests(mutant):
    text = (ROOT / mutant["file"]).read_text()
    assert text.count(mutant["find"]) == 1, f"`find` occurs {text.count(mutant['find'])} times"
    assert mutant["find"] != mutant["replace"]
    for test in mutant["tests"]:
        assert (ROOT / test.split("::")[0]).is_file(), test


def test_mutant_ids_are_unique():
    ids = [m["id"] for m in MUTANTS]
    assert len(ids) == len(set(ids))
