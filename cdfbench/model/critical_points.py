"""Critical points of the density: where grad log rho = 0 in the free space.

Outside every sensing region rho = V^-alpha has no critical point (its gradient points at
the target), so every critical point lies where a bump Psi_k bends rho; a strict local
maximum other than the target is a trap: a gradient-following controller that reaches it
stops there. Found by ``scipy.optimize.root`` from seeded starts spread over the sensing
regions (and the region around them), classified by the eigenvalues of the Hessian of
log rho (a central difference of the analytic gradient; at a critical point it has the
signs of rho's own Hessian, since grad rho = rho grad log rho).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import optimize

HESSIAN_STEP = 1e-6  # relative step of the Hessian's central differences
GRAD_TOL = 1e-8  # |grad log rho| at an accepted root
MERGE = 1e-5  # roots closer than this are one point
EIG_TOL = 1e-7  # an eigenvalue this close to 0 makes the point degenerate


def hessian_log_rho(density, x) -> np.ndarray:
    """The Hessian of log rho at x: central differences of the analytic gradient,
    symmetrised."""
    x = np.asarray(x, dtype=float)
    n = x.size
    H = np.empty((n, n))
    for i in range(n):
        h = HESSIAN_STEP * max(1.0, abs(x[i]))
        e = np.zeros(n)
        e[i] = h
        H[:, i] = (density.grad_log_rho(x + e) - density.grad_log_rho(x - e)) / (2 * h)
    return 0.5 * (H + H.T)


def classify(eigenvalues) -> str:
    """ "maximum" (a trap), "minimum", "saddle" or "degenerate"."""
    eig = np.asarray(eigenvalues)
    if np.any(np.abs(eig) <= EIG_TOL * max(1.0, float(np.max(np.abs(eig))))):
        return "degenerate"
    if np.all(eig < 0):
        return "maximum"
    if np.all(eig > 0):
        return "minimum"
    return "saddle"


def _reach(ob) -> float:
    radius = getattr(ob, "sensing_radius", None)
    if radius is not None:
        return float(radius)
    axes = getattr(ob, "sensing_axes", None)
    return float(np.max(axes)) if axes is not None else 1.0


def seeds(density, per_obstacle: int, seed: int, labelled: bool = False):
    """Starts for the root search: ``per_obstacle`` points uniform in each sensing
    region's bounding box, kept where that region holds them and outside the obstacles
    (``default_rng(seed)``); with ``labelled``, also the index of the region of each."""
    rng = np.random.default_rng(seed)
    n = density.target.size
    points, labels = [], []
    for k, ob in enumerate(density.obstacles):
        if not hasattr(ob, "center"):  # a FunctionObstacle: no region to seed from
            continue
        centre = np.zeros(n)
        centre[list(ob.dims)] = ob.center
        reach = _reach(ob)
        box = rng.uniform(-reach, reach, (8 * per_obstacle, n)) + centre
        ring = (np.asarray(ob.b(box)) <= 0) & (np.asarray(ob.c(box)) > 0)
        kept = box[ring][:per_obstacle]
        points.append(kept)
        labels.append(np.full(len(kept), k))
    pool = np.vstack(points) if points else np.empty((0, n))
    if labelled:
        return pool, (np.concatenate(labels) if labels else np.empty(0, int))
    return pool


ASCENT_STEPS, ASCENT_STEP = 400, 0.05  # the vectorised ascent that finds the maxima' basins
COMPILED_CLIMB = True  # the compiled ascent among circles (False: numpy, the reference)
SETTLED = 50  # an ascent that moved less than 4 steps in its last SETTLED steps has settled


def _packed_spheres(density):
    """(dims, centres, r2, rs2) of a density among Spheres on the same coordinates with a
    diagonal P, for the compiled ascent; None otherwise. A diagonal P keeps the compiled
    gradient equal to numpy's to the bit (with off-diagonal terms the order of V's sums,
    and BLAS's fused multiply-adds in grad V, move the last bits: the Duffing's P)."""
    from cdfbench.model.obstacles import Sphere

    obstacles = density.obstacles
    if not obstacles or not all(type(ob) is Sphere for ob in obstacles):
        return None
    if np.any(density.P != np.diag(np.diagonal(density.P))):
        return None
    dims = {ob.dims for ob in obstacles}
    if len(dims) != 1 or max(next(iter(dims))) >= density.target.size:
        return None  # numpy's path says what is wrong with coordinates the state lacks
    return (
        np.array(next(iter(dims)), dtype=np.int64),
        np.array([ob.center for ob in obstacles], dtype=float),
        np.array([ob.radius**2 for ob in obstacles]),
        np.array([ob.sensing_radius**2 for ob in obstacles]),
    )


@njit(cache=True, error_model="numpy")
def _grad_sphere_row(y, field, e, g):
    """g = grad log rho at y among circles, as :meth:`Density.evaluate` computes it:
    the same operations in the same order, so the same values (zeros may differ in sign,
    which no later step reads). field: (dims, centres, r2, rs2, target, P, alpha)."""
    dims, centres, r2, rs2, target, P, alpha = field
    n, d = y.size, dims.size
    for i in range(n):
        e[i] = y[i] - target[i]
    V = 0.0
    for i in range(n):
        for j in range(n):
            V += e[i] * P[i, j] * e[j]
    for j in range(n):
        grad_v = 0.0
        for i in range(n):
            grad_v += e[i] * P[i, j]
        g[j] = -alpha * (2.0 * grad_v) / V
    for k in range(centres.shape[0]):
        s = 0.0
        for i in range(d):
            s += (y[dims[i]] - centres[k, i]) ** 2
        c, b = s - r2[k], s - rs2[k]
        ring = c > 0.0 and b < 0.0
        dlog_dm = width = 0.0
        if ring:
            width = c - b
            phi = width / c + width / b
            one_minus_psi = 1.0 / (1.0 + np.exp(-phi))
            dlog_dm = one_minus_psi * width**2 * (1.0 / c**2 + 1.0 / b**2)
            if one_minus_psi == 0.0:
                dlog_dm = 0.0
        for j in range(n):  # numpy adds every bump's gradient, 0 off its ring and dims
            if not ring:
                g[j] += 0.0
                continue
            grad_c = 0.0
            for i in range(d):
                if dims[i] == j:
                    grad_c = 2.0 * (y[j] - centres[k, i])
            g[j] += dlog_dm * ((c * grad_c - b * grad_c) / width**2)


@njit(cache=True, error_model="numpy")
def _grad_spheres(X, field):
    """grad log rho at every row of X among circles (compiled)."""
    out = np.empty_like(X)
    e = np.empty(X.shape[1])
    for row in range(X.shape[0]):
        _grad_sphere_row(X[row], field, e, out[row])
    return out


@njit(cache=True, error_model="numpy")
def _climb_spheres(Y, steps, drop_nonfinite, field):
    """:func:`_climb` among circles, compiled: the same normalised steps on the same
    gradient, non-finite rows as numpy treats them (``tests/test_diagnose.py``)."""
    n = Y.shape[1]
    e, g = np.empty(n), np.empty(n)
    for row in range(Y.shape[0]):
        y = Y[row]
        for _ in range(steps):
            if not np.all(np.isfinite(y)):  # numpy: every gradient entry NaN from here on
                if drop_nonfinite:
                    y[:] = np.nan
                break  # without the drop numpy's steps are 0: the row stays as it is
            _grad_sphere_row(y, field, e, g)
            norm = 0.0
            for i in range(n):
                if not np.isfinite(g[i]):
                    g[i] = np.nan if drop_nonfinite else 0.0
                norm += g[i] * g[i]
            root = np.sqrt(norm)
            scale = root if (root > 1.0 or root != root) else 1.0  # np.maximum keeps a NaN
            for i in range(n):
                y[i] += ASCENT_STEP * g[i] / scale
    return Y


def _gradient(density):
    """grad log rho of ``density`` for many rows at once: compiled among circles."""
    packed = _packed_spheres(density) if COMPILED_CLIMB else None
    if packed is None:
        return density.grad_log_rho
    P = np.ascontiguousarray(density.P, dtype=float)

    def grad(X):
        X = np.ascontiguousarray(np.atleast_2d(np.asarray(X, dtype=float)))
        return _grad_spheres(X, (*packed, density.target, P, float(density.alpha)))

    return grad


def _climb(density, X: np.ndarray, steps: int, drop_nonfinite: bool) -> np.ndarray:
    """``steps`` normalised gradient-ascent steps of log rho from every row of X at once.
    Where the gradient is not finite a row stops (``drop_nonfinite``: becomes NaN). Among
    circles the compiled :func:`_climb_spheres` runs it."""
    Y = np.atleast_2d(np.asarray(X, dtype=float)).copy()
    packed = _packed_spheres(density) if COMPILED_CLIMB else None
    if packed is not None:
        P = np.ascontiguousarray(density.P, dtype=float)
        field = (*packed, density.target, P, float(density.alpha))
        return _climb_spheres(Y, steps, drop_nonfinite, field)
    for _ in range(steps):
        with np.errstate(invalid="ignore", divide="ignore"):
            _, g = density.evaluate(Y)
        if drop_nonfinite:
            g = np.where(np.isfinite(g), g, np.nan)
        else:
            g = np.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
        Y += ASCENT_STEP * g / np.maximum(1.0, np.linalg.norm(g, axis=1))[:, None]
    return Y


def _ascend(density, x: np.ndarray) -> np.ndarray:
    """Normalised gradient ascent of log rho from every row of x at once: maxima attract
    it (saddles do not), so its settled end points seed the search for traps."""
    before = _climb(density, x, ASCENT_STEPS - SETTLED, drop_nonfinite=False)
    after = _climb(density, before, SETTLED, drop_nonfinite=False)
    settled = np.linalg.norm(after - before, axis=1) < 4 * ASCENT_STEP  # not travelling
    return after[settled]


def _candidates(density, per_obstacle: int, seed: int) -> np.ndarray:
    """Seeds where |grad log rho| is smallest: in each sensing region, 50 x
    ``per_obstacle`` points are evaluated at once and its ``per_obstacle`` smallest-
    gradient ones kept, each a tenth of the region's reach from the others (a critical
    point's neighbours have small gradients, so a seed in each basin suffices)."""
    pool, labels = seeds(density, 50 * per_obstacle, seed, labelled=True)
    if not len(pool):
        return pool
    norms = np.linalg.norm(np.nan_to_num(density.grad_log_rho(pool), nan=np.inf), axis=1)
    picked: list[np.ndarray] = []
    for k, ob in enumerate(density.obstacles):
        if not np.any(labels == k):
            continue
        spacing, mine = 0.1 * _reach(ob), []
        for i in np.flatnonzero(labels == k)[np.argsort(norms[labels == k])]:
            if len(mine) >= per_obstacle:
                break
            if all(np.linalg.norm(pool[i] - q) > spacing for q in mine):
                mine.append(pool[i])
        picked += mine
    return np.array(picked)


NEWTON_STEPS, NEWTON_MAX_STEP = 60, 0.1  # the vectorised, damped Newton of every seed


def _hessians(density, X: np.ndarray, grad=None) -> np.ndarray:
    """Hessians of log rho at every row of X (central differences, vectorised)."""
    grad = grad or density.grad_log_rho
    n = X.shape[1]
    H = np.empty((len(X), n, n))
    for i in range(n):
        h = HESSIAN_STEP * np.maximum(1.0, np.abs(X[:, i]))
        E = np.zeros_like(X)
        E[:, i] = h
        H[:, :, i] = (grad(X + E) - grad(X - E)) / (2 * h[:, None])
    return 0.5 * (H + np.swapaxes(H, 1, 2))


def _newton(density, X: np.ndarray) -> np.ndarray:
    """Damped Newton steps on grad log rho = 0 from every row of X at once (steps capped
    at NEWTON_MAX_STEP); returns the rows where the gradient nearly vanished."""
    X = X.copy()
    grad = _gradient(density)
    for _ in range(NEWTON_STEPS):
        if not len(X):
            break
        g = grad(X)
        H = _hessians(density, X, grad)
        ok = np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(H), axis=(1, 2))
        X, g, H = X[ok], g[ok], H[ok]
        ok = np.abs(np.linalg.det(H)) > 1e-300
        X, g, H = X[ok], g[ok], H[ok]
        step = np.linalg.solve(H, g[..., None])[..., 0]
        norm = np.linalg.norm(step, axis=1)
        X = X - step * np.minimum(1.0, NEWTON_MAX_STEP / np.maximum(norm, 1e-300))[:, None]
    if not len(X):
        return X
    g = grad(X)
    return X[np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g, axis=1) < 1e-6)]


def critical_points(
    density, *, per_obstacle: int = 64, seed: int = 0, maxima_only: bool = False
) -> list[dict]:
    """The critical points of rho outside the obstacles: one dict per point with ``kind``
    (maximum = trap, minimum, saddle, degenerate), ``x``, ``log_rho``, ``grad_norm``,
    ``hessian_eigenvalues`` (ascending) and ``rings`` (sensing regions that hold it).

    A damped Newton iteration runs from ``per_obstacle`` seeds per sensing region, from the
    smallest-gradient points of each (:func:`_candidates`) and from the end points of a
    gradient ascent (which the maxima attract) at once; ``scipy.optimize.root`` polishes
    each distinct point it found."""
    if not density.obstacles:
        return []
    climbed = _ascend(density, seeds(density, 2 * per_obstacle, seed + 1))
    if maxima_only:  # the ascent's end points are the maxima's basins: enough for traps
        starts = climbed
    else:
        starts = np.vstack(
            [seeds(density, per_obstacle, seed), _candidates(density, 16, seed + 2), climbed]
        )
    roots = _newton(density, starts)
    if len(roots):  # one polish per distinct point
        roots = roots[np.unique(np.round(roots / 1e-4), axis=0, return_index=True)[1]]
    found: list[np.ndarray] = []
    for x0 in roots:
        sol = optimize.root(
            density.grad_log_rho,
            x0,
            jac=lambda x: hessian_log_rho(density, x),
            method="hybr",
            options={"maxfev": 100},
        )
        x = sol.x
        if not np.all(np.isfinite(x)):
            continue
        if np.linalg.norm(density.grad_log_rho(x)) > GRAD_TOL:
            continue
        if any(float(ob.c(x)) <= 0 for ob in density.obstacles):
            continue  # inside an obstacle: rho = 0 there
        if not any(float(ob.b(x)) <= 0 for ob in density.obstacles):
            continue  # outside every ring grad log rho = -alpha grad V / V != 0: escaped
        if any(np.linalg.norm(x - y) < MERGE for y in found):
            continue
        found.append(x)
    points = []
    for x in sorted(found, key=lambda p: tuple(p)):
        eig = np.linalg.eigvalsh(hessian_log_rho(density, x))
        points.append(
            {
                "kind": classify(eig),
                "x": [float(v) for v in x],
                "log_rho": float(density.log_rho(x)),
                "grad_norm": float(np.linalg.norm(density.grad_log_rho(x))),
                "hessian_eigenvalues": [float(v) for v in eig],
                "rings": int(sum(float(ob.b(x)) <= 0 for ob in density.obstacles)),
            }
        )
    return points


def traps(density, **options) -> np.ndarray:
    """The strict local maxima of rho other than the target, (k, n)."""
    options.setdefault("maxima_only", True)
    points = [p["x"] for p in critical_points(density, **options) if p["kind"] == "maximum"]
    return np.array(points).reshape(-1, density.target.size)


def ascent_ends(density, X: np.ndarray) -> np.ndarray:
    """Where the normalised gradient ascent of log rho from each row of X ends (rows that
    reach the target or leave the free space end NaN); a row in a trap's basin ends within
    a few steps of the trap."""
    return _climb(density, X, ASCENT_STEPS, drop_nonfinite=True)


_TRAPS: dict = {}


def cached_traps(density) -> np.ndarray:
    """:func:`traps` of a density, remembered by its obstacles, target, P and alpha (the
    failure causes ask the same scene's density many times)."""
    key = (
        repr([ob.spec() for ob in density.obstacles]),
        density.target.tobytes(),
        density.P.tobytes(),
        density.alpha,
    )
    if key not in _TRAPS:
        _TRAPS[key] = traps(density, per_obstacle=24)
    return _TRAPS[key]
