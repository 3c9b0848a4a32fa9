"""MPC-CBF side by side with CasADi, the tool the peers' MPC-CBF codes are written in: the
same scene, horizon, weights and gamma, at the same solves, in the same run as ours.

Two CasADi formulations, each built once and called with each state's numbers:

- the same condensed QP (``MPCCBF.build_qp``'s rows, linearised along the same plan) through
  CasADi's ``conic`` interface with qpOASES, the QP solver CasADi ships: the same solution
  is expected, so the distance measures agreement;
- the peers' formulation (HybridRobotics/MPC-CBF): states and inputs as decision variables,
  the dynamics as equalities and the discrete CBF h(x_{k+1}) >= (1 - gamma) h(x_k) on the
  exact barrier, solved by IPOPT through ``Opti``, warm started from the shifted plan. It is
  not our QP (we linearise the barrier), so the distance is that of the formulations.

CasADi is an optional extra (``pip install -e ".[casadi]"``), never installed for the tests.
"""

from __future__ import annotations

import time

import numpy as np

from cdfbench.controllers import make_controller


def _qp(reference, x, plan):
    reference._plan = plan
    problem, _ = reference.build_qp(0.0, x)
    return problem


def casadi_comparison(scenario, records, repeat_solves) -> dict:
    """Per-solve seconds (medians) and distances to mpc_exact's solution at ``records``
    ((state, plan, warm rows) as :func:`cdfbench.studies.perf.mpc_solve_states` gives);
    ours timed by ``repeat_solves`` (perf's compiled loop of solves from one plan)."""
    import casadi as ca

    from baselines.mpc_cbf_law import SOLVED, mpc_cbf_solve

    exact = make_controller("mpc_cbf", scenario, solver="mpc_exact")
    exact.reset(scenario)
    reference = make_controller("mpc_cbf", scenario, solver="piqp")
    reference.reset(scenario)
    N, m, n = exact.horizon, exact.n_u, exact.system.n_x
    model, work, u = exact._model, exact._work, np.empty(m)

    def ours(x, plan, warm, repeat=20):
        """The outcome, the plan and the seconds per solve (``repeat`` in a compiled loop,
        as the perf table's MPC-CBF section times them)."""
        work.plan[:], work.state[0] = plan, 1.0
        work.solver.warm[: warm.size], work.solver.warm_count[0] = warm, warm.size
        outcome, _, _ = mpc_cbf_solve(x, model, work, u)
        solution = work.plan.reshape(-1).copy()
        start = time.perf_counter_ns()
        repeat_solves(x, model, work, plan, warm, warm.size, u, repeat)
        return outcome, solution, (time.perf_counter_ns() - start) * 1e-9 / repeat

    first = _qp(reference, *records[0][:2])
    conic = ca.conic("mpc", "qpoases", {"h": ca.Sparsity.dense(*first.P.shape),
                                        "a": ca.Sparsity.dense(*first.G.shape)},
                     {"printLevel": "none", "error_on_fail": False})  # fmt: skip

    opti = ca.Opti()  # the peers' NLP
    X, U, x0 = opti.variable(n, N + 1), opti.variable(m, N), opti.parameter(n)
    A, B = exact.A, exact.B
    keep = 1.0 - exact.gamma
    cost = 0
    for k in range(N):
        opti.subject_to(X[:, k + 1] == ca.DM(A) @ X[:, k] + ca.DM(B) @ U[:, k])
        opti.subject_to(opti.bounded(exact.u_min, U[:, k], exact.u_max))
        e = X[:, k + 1] - exact.target
        cost += (exact.terminal if k == N - 1 else exact.q) * ca.sumsqr(e)
        cost += exact.r * ca.sumsqr(U[:, k])
        for ob in scenario.grown_obstacles:
            dims = list(ob.dims)
            h_now = ca.sumsqr(X[dims, k] - ob.center) - ob.radius**2
            h_next = ca.sumsqr(X[dims, k + 1] - ob.center) - ob.radius**2
            opti.subject_to(h_next >= keep * h_now)
    opti.subject_to(X[:, 0] == x0)
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})

    samples = {"mpc_exact": [], "qpoases": [], "qpoases_internal": [], "ipopt": []}
    qp_gap, nlp_gap, nlp_failed, used = [], [], {}, 0
    for x, plan, warm in records:
        outcome, mine, mine_time = ours(x, plan, warm)
        if outcome != SOLVED:
            continue  # the relaxed QP is not what the peers solve
        used += 1
        samples["mpc_exact"].append(mine_time)
        problem = _qp(reference, x, plan)
        start = time.perf_counter_ns()
        for _ in range(5):
            out = conic(h=problem.P, g=problem.q, a=problem.G, lba=-np.inf, uba=problem.h,
                        lbx=problem.lb, ubx=problem.ub)  # fmt: skip
        samples["qpoases"].append((time.perf_counter_ns() - start) * 1e-9 / 5)
        samples["qpoases_internal"].append(conic.stats()["t_wall_solver"])
        qp_gap.append(float(np.max(np.abs(np.asarray(out["x"]).ravel() - mine))))
        opti.set_value(x0, x)
        shifted = np.vstack([plan[1:], plan[-1:]])  # and the states it predicts from x
        predicted = (exact.Phi @ x + exact.Gamma @ shifted.reshape(-1)).reshape(N, n)
        opti.set_initial(U, shifted.T)
        opti.set_initial(X, np.vstack([x, predicted]).T)
        start = time.perf_counter_ns()
        try:
            solution = opti.solve()
            first_input = np.asarray(solution.value(U[:, 0])).ravel()
            nlp_gap.append(float(np.max(np.abs(first_input - mine[:m]))))
        except RuntimeError:  # IPOPT did not converge: its status is counted
            status = opti.debug.stats()["return_status"]
            nlp_failed[status] = nlp_failed.get(status, 0) + 1
        samples["ipopt"].append((time.perf_counter_ns() - start) * 1e-9)
    return {
        "solves": used,
        "median": {k: float(np.nanmedian(v)) for k, v in samples.items()},
        "qp_gap_max": float(np.max(qp_gap)),
        "nlp_first_input_gap_median": float(np.median(nlp_gap)) if nlp_gap else np.nan,
        "nlp_first_input_gap_max": float(np.max(nlp_gap)) if nlp_gap else np.nan,
        "nlp_failed": nlp_failed,
        "casadi_version": ca.__version__,
    }


def casadi_lines(scenario, records, repeat_solves) -> list[str]:
    """The section of ``reports/perf.txt``; one line if CasADi is not installed."""
    import importlib.util

    if importlib.util.find_spec("casadi") is None:
        return ["MPC-CBF against CasADi: not measured (CasADi is not installed; "
                "pip install -e \".[casadi]\")"]  # fmt: skip
    got = casadi_comparison(scenario, records, repeat_solves)
    med = got["median"]
    ours = med["mpc_exact"]
    return [
        f"MPC-CBF against CasADi {got['casadi_version']} at the same {got['solves']} solves "
        "(those whose QP is feasible; per solve, medians of 20 in a compiled loop, 5 calls, 1 "
        "call; the ways taking turns):",
        f"  mpc_exact, compiled solve (rows and QP)      {ours * 1e6:9.2f} us      1.00 x",
        f"  the same QP, CasADi conic + qpOASES          {med['qpoases'] * 1e6:9.2f} us   "
        f"{med['qpoases'] / ours:7.1f} x   (qpOASES' own clock "
        f"{med['qpoases_internal'] * 1e6:.1f} us)",
        f"  the peers' NLP (exact barrier), Opti + IPOPT {med['ipopt'] * 1e6:9.0f} us   "
        f"{med['ipopt'] / ours:7.0f} x",
        f"  distance to mpc_exact's solution: qpOASES max {got['qp_gap_max']:.1e}; IPOPT's "
        f"first input median {got['nlp_first_input_gap_median']:.2g}, max "
        f"{got['nlp_first_input_gap_max']:.2g} where it converged (a different problem: the "
        "barrier not linearised)",
        "  IPOPT did not converge at: "
        + (", ".join(f"{k} {v}" for k, v in got["nlp_failed"].items()) or "none"),
    ]
