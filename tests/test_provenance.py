"""Every results file records the software that wrote it; constraints.txt pins the committed
results' versions; compare and reproduce say when the software differs."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from cdfbench.bench import provenance

ROOT = Path(__file__).parent.parent


def test_a_record_is_read_back_per_file(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    provenance.record(a)
    provenance.record(b, versions={"numpy": "1.0"})
    assert provenance.recorded(a) == provenance.running_versions()
    assert provenance.recorded(b) == {"numpy": "1.0"}  # b's record leaves a's alone
    assert provenance.recorded(tmp_path / "c.csv") == {}
    assert not list(tmp_path.glob(".*tmp"))  # written atomically, nothing left behind


def test_the_record_names_the_numerical_stack():
    versions = provenance.running_versions()
    for name in ("cdfbench", "python", "numpy", "scipy", "numba", "qpsolvers", "piqp", "osqp",
                 "clarabel", "machine"):  # fmt: skip
        assert versions[name], name


def test_a_damaged_record_counts_as_none(tmp_path):
    (tmp_path / provenance.FILE_NAME).write_text("this is [not toml")
    assert provenance.recorded(tmp_path / "results.csv") == {}


def test_differences_name_each_changed_component():
    a = {"python": "3.11.7", "numpy": "2.4.5", "scipy": "1.17.1"}
    b = {"python": "3.11.7", "numpy": "2.4.6", "piqp": "0.7.0"}
    assert provenance.differences(a, b) == [
        "numpy 2.4.5 -> 2.4.6", "scipy 1.17.1 -> absent", "piqp absent -> 0.7.0"
    ]  # fmt: skip
    assert provenance.differences(a, a) == []


def test_warnings_say_what_differs(tmp_path, capsys):
    results = tmp_path / "results.csv"
    assert provenance.warn_if_different(results) == ["unrecorded"]
    assert "records no versions" in capsys.readouterr().err
    provenance.record(results)
    assert provenance.warn_if_different(results) == []
    assert capsys.readouterr().err == ""
    provenance.record(results, versions={**provenance.running_versions(), "numpy": "0.1"})
    assert provenance.warn_if_different(results)[0].startswith("numpy 0.1 ->")
    assert "other software" in capsys.readouterr().err


def test_every_committed_results_file_has_its_versions():
    """The committed results were written by recorded software, one version set for all."""
    tables = [tomllib.loads(p.read_text()) for p in (ROOT / "results").rglob("versions.toml")]
    assert tables, "results/ holds no versions.toml"
    versions = {tuple(sorted(v.items())) for t in tables for v in t.values()}
    assert len(versions) == 1, "the committed results mix software versions"
    assert provenance.recorded(ROOT / "results" / "results.csv")


def test_constraints_pin_the_versions_of_the_committed_results():
    was = provenance.recorded(ROOT / "results" / "results.csv")
    pins = dict(
        re.fullmatch(r"([A-Za-z0-9_.\-]+)==(\S+)", line).groups()
        for line in (ROOT / "constraints.txt").read_text().splitlines()
        if line and not line.startswith("#")
    )
    pins = {name.lower().replace("_", "-"): version for name, version in pins.items()}
    recorded = {n: v for n, v in was.items() if n not in ("cdfbench", "python", "machine")}
    assert recorded, "the record names no packages"
    for name, version in recorded.items():
        assert pins.get(name) == version, f"constraints.txt pins {name} {pins.get(name)}"
    header = (ROOT / "constraints.txt").read_text().splitlines()[:6]
    assert any(f"Python {was['python']}" in line for line in header)


@pytest.mark.parametrize("same", [True, False])
def test_compare_states_whether_the_software_is_the_same(tmp_path, same):
    from cdfbench.studies.compare import software_line

    for name in ("a", "b"):
        (tmp_path / name / "results").mkdir(parents=True)
    provenance.record(tmp_path / "a" / "results" / "results.csv")
    versions = provenance.running_versions()
    if not same:
        versions["scipy"] = "1.0.0"
    provenance.record(tmp_path / "b" / "results" / "results.csv", versions=versions)
    line = software_line(tmp_path / "a", tmp_path / "b")
    if same:
        assert line.startswith("Software: the same in both")
    else:
        assert f"scipy {provenance.running_versions()['scipy']} -> 1.0.0" in line
