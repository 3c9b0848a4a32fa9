"""Each bad input's message, and docs/errors.md as generated from them."""

from __future__ import annotations

from pathlib import Path

import pytest
from error_cases import CASES, document

DOC = Path(__file__).parent.parent / "docs" / "errors.md"


def test_enough_cases():
    assert len(CASES) >= 25


@pytest.mark.parametrize("description, run, expected", CASES, ids=[c[0][:50] for c in CASES])
def test_message(description, run, expected):
    code, message = run()
    assert code == 2
    assert expected in message
    assert "Traceback" not in message


def test_document_is_current():
    assert DOC.read_text() == document(), "run: python tests/error_cases.py > docs/errors.md"
