"""The radiosity pass (first pass of every method): element mesh -> Monte Carlo form factors ->
Jacobi or shooting -> a :class:`~radiosity_cl.radiosity.solution.Solution` saved to a file.

Modules: ``formfactors`` (rays and integer hit counts -> sparse F, ``kernels/formfactor.cl``),
``sparse`` (the CSR matrix F), ``sell`` (F's layout on the device, ``kernels/solve.cl``),
``solvers`` (device Jacobi, Southwell shooting), ``solution`` (arrays,
per-vertex values, the file), ``api`` (``solve()``, also ``Context.solve``), ``cli``
(``radiosity-cl solve``), ``testscenes`` (closed-form geometry for tests and benchmarks).
The element mesh itself is ``radiosity_cl.geometry.elements``.
"""

#: the solvers ``api.solve`` / ``radiosity-cl solve --solver`` offer
SOLVERS = ("jacobi", "shooting", "stochastic")
#: the default: the one with the lower error at equal time on ``benchmarks/radiosity.py --sections
#: stochastic`` (benchmarks/README.md, "Stochastic Jacobi")
DEFAULT_SOLVER = "stochastic"
