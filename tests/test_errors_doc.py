"""Each bad input, through the command line: exit 2, its message, no traceback, no file
written or changed; and docs/errors.md as generated from them."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from error_cases import CASES, document, outcomes, without_progress

from cdfbench.__main__ import make_parser

DOC = Path(__file__).parent.parent / "docs" / "errors.md"


def test_enough_cases_and_every_command():
    assert len(CASES) >= 60
    commands = set(make_parser()._subparsers._group_actions[0].choices)
    tried = {arg for case in CASES for arg in case.argv[:3] if arg in commands}
    assert tried == commands, commands - tried


@pytest.mark.parametrize("index", range(len(CASES)), ids=[c.description[:50] for c in CASES])
def test_message(index):
    case, (code, message, changed) = CASES[index], outcomes()[index]
    assert code == 2, message
    assert changed == (), f"a refused input changed {changed}"
    assert case.expected in message
    assert "Traceback" not in message
    lines = message.splitlines()
    if case.argv[:1] == ("check-scenario",) and len(case.argv) > 1:  # a line per problem
        assert all(line.split(":")[0].endswith(".toml") for line in lines), message
        assert len(lines) == 1 or "several problems" in case.description, message
    else:  # one error line (argparse also prints its usage; run, what it was about to do)
        assert sum("error:" in line for line in lines) == 1, message


def test_document_holds_nothing_of_the_machine():
    """No elapsed time, rate, progress bar or absolute path: the document must be the same
    on every machine and under any load, or the test above fails by chance."""
    text = DOC.read_text()
    assert not re.search(r"\[\d\d:\d\d|\d+:\d\d<|\?\w+/s|\d\w*/s\b", text)
    assert "%|" not in text.replace("%/", "%|")
    assert not re.search(r"(?<![\w.])/(tmp|work|root|home|usr)/", text)


def test_progress_bars_are_left_out():
    stderr = ("cdfbench: 40 runs\n  0%|          | 0/40 [00:00<?, ?run/s]\r"
              " 45%|####5     | 18/40 [00:03<00:04,  5.01run/s, duffing: reached]\n"
              "cdfbench: error: unreachable")  # fmt: skip
    assert without_progress(stderr) == "cdfbench: 40 runs\ncdfbench: error: unreachable"


def test_document_is_current():
    assert DOC.read_text() == document(), "run: python tests/error_cases.py > docs/errors.md"
