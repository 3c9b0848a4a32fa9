"""The README's Python examples run as written and print the numbers the README shows."""

from __future__ import annotations

import re
import sys
from pathlib import Path

README = Path(__file__).parent.parent / "README.md"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def printed_claims(block: str) -> dict[int, str]:
    """Line number -> the output a ``print(...)  # output`` line of the block promises."""
    claims = {}
    for number, line in enumerate(block.splitlines(), start=1):
        code, _, comment = line.partition("  # ")
        if code.lstrip().startswith("print(") and comment:
            claims[number] = comment.strip()
    return claims


def matches(claim: str, output: str) -> bool:
    """Same words, and every number equal to the digits the claim prints."""
    claim, output = (re.sub(r"\s+\]", "]", re.sub(r"\[\s+", "[", t)) for t in (claim, output))
    if NUMBER.sub("#", claim).split() != NUMBER.sub("#", output).split():
        return False
    wanted, got = NUMBER.findall(claim), NUMBER.findall(output)
    if len(wanted) != len(got):
        return False
    for w, g in zip(wanted, got):
        decimals = len(w.partition(".")[2]) if "e" not in w else None
        if decimals is None:
            if abs(float(g) - float(w)) > 0.5 * 10 ** (int(w.split("e")[1]) - 1):
                return False
        elif round(float(g), decimals) != float(w):
            return False
    return True


def test_matches_reads_digits():
    assert matches("reached 30.58 [1.0046 0.0019]", "reached 30.580000000001 [1.00459 0.00191]")
    assert not matches("reached 30.58 [1.0046 0.0019]", "reached 21.52 [1.00459 0.00191]")
    assert not matches("reached 30.58", "stalled 30.58")


def test_readme_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = python_blocks()
    assert len(blocks) >= 2
    namespace: dict = {}
    checked = 0
    for block in blocks:
        printed: dict[int, str] = {}

        def record(*args, sep=" ", printed=printed, **_):
            printed[sys._getframe(1).f_lineno] = sep.join(str(a) for a in args)

        namespace["print"] = record
        exec(compile(block, str(README), "exec"), namespace)
        for line, claim in printed_claims(block).items():
            assert matches(claim, printed[line]), (
                f"README promises {claim!r}, got {printed[line]!r}"
            )
            checked += 1
    assert checked == sum(len(printed_claims(b)) for b in blocks) == 3
    for name in ("fig1_density.png", "fig2_duffing.png", "fig3_dubins.png"):
        assert (tmp_path / "reports" / "figures" / name).stat().st_size > 10_000
    assert namespace["traj"].status == "reached"


def test_duffing_example_is_a_knife_edge():
    """What the README says of the example's time instead of printing it: thirteen starts
    1e-12 apart all reach, in about 8 to 13 s (8.34 to 12.39 s when written), relaxing a
    handful to a few dozen QPs (6 to 35). Were the time stable, the README would be wrong
    to call it a knife-edge, and this fails too."""
    import numpy as np

    import cdfbench as cb

    scenario = cb.duffing_scenario()
    controller = cb.make_controller("qp_cdf", scenario, solver="cdf_exact")
    start = np.asarray(scenario.initial_states[0], dtype=float)
    runs = [cb.rollout(scenario, controller, start + [k * 1e-12, 0.0]) for k in range(-6, 7)]
    assert {traj.status for traj in runs} == {"reached"}
    times = [traj.t[-1] for traj in runs]
    relaxed = [sum(info.fallback_used for info in traj.infos) for traj in runs]
    assert 8.0 <= min(times) and max(times) <= 13.0 and max(times) - min(times) > 2.0
    assert 1 <= min(relaxed) and max(relaxed) <= 60 and len(set(relaxed)) > 3
