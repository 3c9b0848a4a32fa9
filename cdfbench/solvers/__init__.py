"""How a QP is solved: the qpsolvers bridge and the exact structure-exploiting solvers
(``cdf_exact`` for QP-CDF, ``cbf_exact`` for CLF-CBF-QP) with their compiled rows and step."""
