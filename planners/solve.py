"""One call for every problem and backend: ``solve(problem, options) -> Plan``.

Ctrl-C during an OR-Tools search stops it within milliseconds and raises :class:`PlanInterrupted`
(a ``KeyboardInterrupt``) carrying the best plan found so far, or a plain ``KeyboardInterrupt``
if there is none yet.
"""

from __future__ import annotations

from .problems import (
    ColourProblem,
    DeadlineTSPProblem,
    Plan,
    PlanError,
    PlanInterrupted,
    SolverOptions,
    TSPProblem,
    TSPTWProblem,
)

__all__ = ["PlanInterrupted", "solve"]


def solve(problem, options: SolverOptions | None = None) -> Plan:
    """Solve ``problem`` with the backend named in ``options.method`` (default: exact)."""
    options = options or SolverOptions()
    method = options.method
    if isinstance(problem, ColourProblem):
        if method != "exact":
            raise PlanError(f"ColourMatch problems have only the exact solver, not {method!r}")
        from .exact import solve_colour

        return solve_colour(problem, options)
    if method == "exact":
        from . import exact

        if isinstance(problem, TSPProblem):
            return exact.solve_tsp(problem, options)
        if isinstance(problem, TSPTWProblem):
            return exact.solve_tsptw(problem, options)
        if isinstance(problem, DeadlineTSPProblem):
            return exact.solve_deadline(problem, options)
    elif method == "ortools":
        from . import _ortools

        if isinstance(problem, TSPProblem):
            return _ortools.solve_tsp(problem, options)
        if isinstance(problem, TSPTWProblem):
            return _ortools.solve_tsptw(problem, options)
        if isinstance(problem, DeadlineTSPProblem):
            return _ortools.solve_deadline(problem, options)
    elif method in ("python-tsp", "python-tsp-heuristic"):
        try:
            from . import _pythontsp
        except ModuleNotFoundError as error:
            if not (error.name or "").startswith("python_tsp"):
                raise
            raise PlanError(
                f"method {method!r} needs python-tsp, an optional extra: pip install 'combrl[python-tsp]' "
                "(or use method 'exact' or 'ortools')"
            ) from None

        if isinstance(problem, TSPProblem):
            return _pythontsp.solve_tsp(problem, options, heuristic=method == "python-tsp-heuristic")
        raise PlanError("python-tsp solves plain TSPs only; use method='exact' or 'ortools'")
    raise PlanError(f"no solver for {type(problem).__name__} with method {method!r}")
