"""The diagnosis: critical points found and classified on scenes built to have them, and
the closed-loop certificate's divergence against analytic ones."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from cdfbench.model.critical_points import critical_points, hessian_log_rho
from cdfbench.model.density import Density
from cdfbench.model.obstacles import Sphere
from cdfbench.model.systems import Duffing, SingleIntegrator
from cdfbench.studies.diagnose import certificate

TARGET, P = (10.0, 0.0), np.eye(2)


def test_one_circle_has_one_saddle_and_no_trap():
    points = critical_points(Density([Sphere((5.0, 0.0), 1.0, 1.5)], TARGET, P, 0.2))
    assert [p["kind"] for p in points] == ["saddle"]
    assert points[0]["x"][1] == pytest.approx(0.0, abs=1e-9)  # on the axis, behind it
    assert points[0]["x"][0] < 4.0 and points[0]["rings"] == 1


def test_two_overlapping_rings_make_a_trap_between_them():
    obstacles = [Sphere((5.0, 1.2), 1.0, 2.0), Sphere((5.0, -1.2), 1.0, 2.0)]
    density = Density(obstacles, TARGET, P, 0.2)
    points = critical_points(density)
    traps = [p for p in points if p["kind"] == "maximum"]
    assert len(traps) == 1 and traps[0]["rings"] == 2
    x = np.array(traps[0]["x"])
    assert x[1] == pytest.approx(0.0, abs=1e-9) and x[0] < 5.0  # on the axis, before the gap
    assert np.linalg.norm(density.grad_log_rho(x)) < 1e-8
    assert max(traps[0]["hessian_eigenvalues"]) < 0
    # a maximum: rho is smaller on a small circle around it
    ring = x + 1e-3 * np.column_stack([np.cos(np.arange(16)), np.sin(np.arange(16))])
    assert np.all(density.log_rho(ring) < density.log_rho(x))
    assert {p["kind"] for p in points} == {"maximum", "saddle"}


def test_no_obstacle_no_critical_point():
    assert critical_points(Density([], TARGET, P, 0.2)) == []


def test_hessian_of_log_rho_against_second_differences():
    density = Density([Sphere((5.0, 1.0), 1.0, 2.0)], TARGET, P, 0.3)
    x, h = np.array([4.2, -0.3]), 1e-4
    H = hessian_log_rho(density, x)
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * h, np.eye(2)[j] * h
            f = density.log_rho
            fd = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (4 * h * h)
            assert H[i, j] == pytest.approx(fd, rel=1e-4, abs=1e-4)


class Linear:
    """u = -k (x - x_T) on the input coordinates."""

    def __init__(self, k, target, g):
        self.k, self.target, self.g = k, np.asarray(target, float), np.asarray(g, float)

    def control(self, t, x):
        return -self.k * self.g.T @ (x - self.target), None


@pytest.mark.parametrize("alpha", [0.2, 1.0, 2.5])
def test_certificate_equals_the_analytic_divergence_for_linear_feedback(alpha):
    """rho = V^-alpha, F = -k (x - x_T): div(rho F) / rho = k (2 alpha - n) everywhere."""
    density = Density([], TARGET, P, alpha)
    system = SingleIntegrator(2)
    controller = Linear(0.7, TARGET, np.eye(2))
    for x in ([0.0, 0.0], [3.0, -2.0], [9.0, 1.5]):
        expected = 0.7 * (2 * alpha - 2)
        assert certificate(controller, system, density, np.array(x)) == pytest.approx(
            expected, abs=1e-6
        )


def test_certificate_with_a_drift_and_an_obstacle():
    """Duffing: div f = -damping and div(g u) = -k for u = -k x_2 (g = e_2), so
    div(rho F) / rho = -damping - k + grad log rho . F."""
    system = Duffing(0.1)
    density = Density([Sphere((0.0, 0.0), 0.5, 0.7)], (1.0, 0.0), P, 0.2)
    controller = Linear(0.8, (1.0, 0.0), system.g(np.zeros(2)))
    x = np.array([-0.4, 0.45])  # inside the sensing ring, outside the obstacle
    F = system.f(x) + system.g(x) @ controller.control(0, x)[0]
    expected = -0.1 - 0.8 + density.grad_log_rho(x) @ F
    assert certificate(controller, system, density, x) == pytest.approx(expected, abs=1e-6)


def test_diagnose_command_writes_the_critical_points(tmp_path):
    code = subprocess.run(
        [sys.executable, "-m", "cdfbench", "diagnose", "--suite", "duffing", "--out",
         str(tmp_path), "--resolution", "12"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert code.returncode == 0, code.stderr
    points = pd.read_csv(tmp_path / "diagnosis" / "critical_points.csv")
    assert list(points.columns) == [
        "scenario", "kind", "x", "log_rho", "grad_norm", "hessian_eigenvalues", "rings"
    ]  # fmt: skip
    assert all(len(json.loads(x)) == 2 for x in points["x"])
    summary = pd.read_csv(tmp_path / "diagnosis" / "summary.csv")
    assert 0 <= summary["certificate_fails_qp_cdf"].iloc[0] <= 1
    assert (tmp_path / "diagnosis" / "diagnosis_duffing.png").exists()


def test_the_vectorised_certificate_equals_the_one_point_certificate():
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.studies.diagnose import certificate_map, design_controller, grid

    scene = suite_scenarios("random_obstacles", 0)[0]
    xy, _, free = grid(scene, 15)
    controller = design_controller(scene, "grad_rho")
    density = design_controller(scene, "qp_cdf").density
    fast = certificate_map(scene, "grad_rho", density, xy, free)
    rows = np.flatnonzero(free)[::7]
    one_by_one = [controller.control(0, x)[0] for x in xy[rows]]
    assert np.allclose(controller.control_many(xy[rows]), one_by_one, rtol=1e-12, atol=1e-15)
    slow = [certificate(controller, scene.design().system, density, xy[i]) for i in rows]
    assert fast[rows] == pytest.approx(slow, rel=1e-9, abs=1e-9)


def test_critical_points_in_three_dimensions():
    """The 2-D pair of overlapping rings as spheres in 3-D: the same points on the plane
    z = 0, where the 2-D trap turns into a saddle (rho grows off the plane there)."""
    obstacles = [Sphere((5.0, 1.2, 0.0), 1.0, 2.0), Sphere((5.0, -1.2, 0.0), 1.0, 2.0)]
    density = Density(obstacles, (10.0, 0.0, 0.0), np.eye(3), 0.2)
    points = critical_points(density)
    assert points and all(abs(p["x"][2]) < 1e-8 for p in points)
    between = [p for p in points if abs(p["x"][1]) < 1e-8 and p["x"][0] < 4.0]
    assert len(between) == 1 and between[0]["x"][0] == pytest.approx(3.508, abs=1e-3)
    assert between[0]["kind"] == "saddle" and between[0]["hessian_eigenvalues"][-1] > 0


def test_the_compiled_ascent_equals_numpys_to_the_bit():
    """The failure causes climb log rho from every stopped run (decision X4): among circles
    with a diagonal P the compiled gradient and ascent give numpy's numbers exactly, so the
    committed causes do not move; any other density keeps the numpy path."""
    import cdfbench.model.critical_points as cp
    from cdfbench.bench.suites import suite_scenarios
    from cdfbench.bench.suites.duffing import duffing_scenario
    from cdfbench.model.density import Density
    from cdfbench.model.lqr import compute_lqr

    fields = [s for s in suite_scenarios("random_obstacles", 0) if s.system.name == "dubins"]
    for scene in [fields[0].design(), *suite_scenarios("random_obstacles", 1)[:1]]:
        P = compute_lqr(scene.system, scene.target).P
        for alpha in (0.2, 14.1):
            density = Density(scene.grown_obstacles, scene.target, P, alpha)
            odd = [[np.nan, 0.0], [np.inf, 0.0], [0.0, np.nan], [*scene.target]]  # as numpy
            rows = np.random.default_rng(0).uniform(-3, 12, (50, 2))
            X = np.vstack([cp.seeds(density, 16, 1), rows, odd])
            assert cp._packed_spheres(density) is not None
            ends = {}
            for compiled in (False, True):
                cp.COMPILED_CLIMB = compiled
                try:
                    grad = cp._gradient(density)(X)
                    climbed = cp._climb(density, X, 60, False)
                    ends[compiled] = (grad, cp.ascent_ends(density, X), climbed, cp.traps(density))
                finally:
                    cp.COMPILED_CLIMB = True
            for numpy_, compiled_ in zip(ends[False], ends[True]):
                np.testing.assert_array_equal(numpy_, compiled_)
                assert np.array_equal(np.signbit(numpy_), np.signbit(compiled_))  # to the bit
    duffing = duffing_scenario()
    P = compute_lqr(duffing.system, duffing.target).P
    assert cp._packed_spheres(Density(duffing.grown_obstacles, duffing.target, P, 0.2)) is None
