"""The density and its bump against the paper's formulas and central finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from cdfbench.model.density import Density, bump, compute_bump
from cdfbench.model.obstacles import Ellipse, FunctionObstacle, Sphere
from cdfbench.model.velocity_aware import VelocityAwareSphere

H = 1e-6

OBSTACLES = {
    "circle": Sphere((0.2, -0.1), 0.5, 0.9),
    "ellipse": Ellipse((0.1, 0.3), (0.6, 0.3), angle=0.7, sensing_axes=(1.0, 0.7)),
    "sphere3": Sphere((0.0, 0.1, -0.2), 0.4, 0.8),
    "function": FunctionObstacle(
        c=lambda x: x[0] ** 2 + 2 * x[1] ** 2 - 0.25,
        b=lambda x: x[0] ** 2 + 2 * x[1] ** 2 - 0.81,
        n_x=2,
    ),
    # on a double integrator's state (p, v): c = h + h'/gamma_c (decision V1)
    "velocity_aware": VelocityAwareSphere(Sphere((0.2, -0.1), 0.5, 0.9), (2, 3), gamma_c=1.3),
}


def paper_psi(c, b):
    """Psi_k written exactly as in the paper (Section II-A)."""
    if c <= 0:
        return 0.0
    if b > 0:
        return 1.0
    m = c / (c - b)
    p, q = np.exp(-1 / m), np.exp(-1 / (1 - m))
    return p / (p + q)


def ring_points(ob, rng, count=40):
    """Random points inside the sensing ring of ``ob`` (where the bump is non-trivial)."""
    dim = len(ob.dims)
    points = []
    while len(points) < count:
        x = rng.uniform(-1.2, 1.2, size=dim)
        if ob.c(x) > 1e-3 and ob.b(x) < -1e-3:
            points.append(x)
    return np.array(points)


def fd_grad(fun, x):
    grad = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = H
        grad[i] = (fun(x + e) - fun(x - e)) / (2 * H)
    return grad


@pytest.mark.parametrize("name", OBSTACLES)
def test_bump_matches_paper_formula(name, rng):
    ob = OBSTACLES[name]
    dim = len(ob.dims)
    for x in rng.uniform(-1.2, 1.2, size=(200, dim)):
        assert bump(ob, x) == pytest.approx(paper_psi(ob.c(x), ob.b(x)), rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("name", OBSTACLES)
def test_grad_log_bump_matches_finite_differences(name, rng):
    ob = OBSTACLES[name]
    for x in ring_points(ob, rng):
        _, grad = compute_bump(ob, x)
        fd = fd_grad(lambda y: compute_bump(ob, y)[0], x)
        assert np.allclose(grad, fd, rtol=1e-5, atol=1e-6), (x, grad, fd)


def test_bump_derivative_in_m_matches_finite_differences():
    """d log psi / dm = (1 - psi)(1/m^2 + 1/(1-m)^2), checked on the paper's psi(m)."""

    def log_psi(m):
        return np.log(np.exp(-1 / m) / (np.exp(-1 / m) + np.exp(-1 / (1 - m))))

    ob = Sphere((0.0, 0.0), 1.0, 2.0)  # c = r^2 - 1, b = r^2 - 4: m = (r^2 - 1) / 3
    for m in np.linspace(0.05, 0.95, 19):
        x = np.array([np.sqrt(1 + 3 * m), 0.0])
        _, grad = compute_bump(ob, x)
        dm_dr = 2 * x[0] / 3
        fd = (log_psi(m + H) - log_psi(m - H)) / (2 * H)
        assert grad[0] / dm_dr == pytest.approx(fd, rel=1e-6, abs=1e-8)


def test_bump_values_in_each_region():
    ob = Sphere((0.0, 0.0), 0.5, 0.7)
    assert bump(ob, np.array([0.1, 0.1])) == 0.0
    assert bump(ob, np.array([0.5, 0.0])) == 0.0  # boundary belongs to the obstacle
    assert bump(ob, np.array([0.7, 0.0])) == 1.0
    assert bump(ob, np.array([2.0, 0.0])) == 1.0
    inner, outer = bump(ob, np.array([0.55, 0.0])), bump(ob, np.array([0.65, 0.0]))
    assert 0 < inner < outer < 1
    # smooth at the sensing boundary: gradient vanishes
    _, grad = compute_bump(ob, np.array([0.7 - 1e-4, 0.0]))
    assert np.linalg.norm(grad) < 1e-6


def make_density(dim, rng):
    obstacles = (
        [OBSTACLES["sphere3"]]
        if dim == 3
        else [
            OBSTACLES["circle"],
            OBSTACLES["ellipse"],  # its sensing region overlaps the circle's
        ]
    )
    A = rng.normal(size=(dim, dim))
    P = A @ A.T + dim * np.eye(dim)
    return Density(obstacles, target=np.full(dim, 1.5), P=P, alpha=0.3)


@pytest.mark.parametrize("dim", [2, 3])
def test_density_gradients_match_finite_differences(dim, rng):
    density = make_density(dim, rng)
    checked = 0
    for x in rng.uniform(-1.0, 1.0, size=(300, dim)):
        if density.rho(x) <= 0:
            continue
        log_rho, grad_log = density.evaluate(x)
        fd_log = fd_grad(density.log_rho, x)
        assert np.allclose(grad_log, fd_log, rtol=1e-5, atol=1e-5)
        fd = fd_grad(density.rho, x)
        assert np.allclose(density.grad_rho(x), fd, rtol=1e-5, atol=1e-7)
        checked += 1
    assert checked > 100


def test_density_product_and_target():
    ob1, ob2 = Sphere((0.0, 0.0), 0.5, 1.0), Sphere((0.8, 0.0), 0.3, 0.6)
    density = Density([ob1, ob2], target=(3.0, 0.0), P=np.eye(2), alpha=0.2)
    x = np.array([0.6, 0.55])  # in both sensing rings
    expected = bump(ob1, x) * bump(ob2, x) / density.V(x) ** 0.2
    assert density.rho(x) == pytest.approx(expected, rel=1e-12)
    assert density.rho(np.array([0.0, 0.1])) == 0.0
    assert np.all(density.grad_rho(np.array([0.0, 0.1])) == 0.0)
    # rho grows towards the target
    assert density.rho(np.array([2.9, 0.0])) > density.rho(np.array([2.0, 0.0]))


def test_density_vectorised_matches_pointwise(rng):
    density = make_density(2, rng)
    xs = rng.uniform(-1, 1, size=(50, 2))
    log_rho, grad = density.evaluate(xs)
    for i, x in enumerate(xs):
        lr, g = density.evaluate(x)
        assert log_rho[i] == pytest.approx(lr, rel=1e-13) or (np.isinf(lr) and np.isinf(log_rho[i]))
        assert np.allclose(grad[i], g, rtol=1e-13, atol=0)
