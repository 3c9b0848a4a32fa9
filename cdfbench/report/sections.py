"""The report's sections, as each study writes them: a markdown file in the reports directory
whose first line says what it is (its title, a one-line summary, where it goes and in what
order). ``report`` assembles what is on disk: the parts are linked from README.md, the grid's
sections stitched into grid.md, and the report knows no study by name, so a study adds its
section by writing it (docs/extending.md)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import NamedTuple

MARK = "<!-- cdfbench section "
PLACES = ("part", "grid")  # a page of its own linked from README.md, or a section of grid.md


class Section(NamedTuple):
    """A section file's header and body."""

    name: str  # the file's name in the reports directory
    title: str
    summary: str  # README.md's line for a part
    place: str  # one of PLACES
    order: int  # the sections' order in README.md's contents and in grid.md
    body: str  # the file's text after the header line


def header(title: str, summary: str, place: str, order: int) -> str:
    """The first line of a section file."""
    if place not in PLACES:
        raise ValueError(f"a section goes in one of {PLACES}, not {place!r}")
    fields = {"title": title, "summary": summary, "place": place, "order": int(order)}
    return MARK + json.dumps(fields) + " -->"


def write_section(path, body: str, *, title: str, summary: str, place: str, order: int) -> Path:
    """Write ``body`` under its header to ``path``, atomically (a report read meanwhile sees
    the old section or the new one, never half of one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(header(title, summary, place, order) + "\n" + body.strip("\n") + "\n")
    os.replace(tmp, path)
    return path


def body_of(path) -> str:
    """A section file's text without its header (the whole text of a file without one)."""
    text = Path(path).read_text()
    return text.split("\n", 1)[1] if text.startswith(MARK) else text


def read_sections(reports_dir) -> list[Section]:
    """Every section file in ``reports_dir`` (``*.md`` whose first line is a header), in
    their order; a file without a header is not a section (README.md, grid.md)."""
    found = []
    for path in sorted(Path(reports_dir).glob("*.md")):
        with path.open() as handle:
            first = handle.readline()
        if not first.startswith(MARK):
            continue
        fields = json.loads(first[len(MARK) :].rstrip().removesuffix("-->"))
        found.append(Section(name=path.name, body=body_of(path), **fields))
    return sorted(found, key=lambda s: (s.order, s.name))


__all__ = ["MARK", "PLACES", "Section", "body_of", "header", "read_sections", "write_section"]
