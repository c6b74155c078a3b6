"""The Exudyn engine's solver settings (docs/exudyn.md), its console switch and its errors."""

from __future__ import annotations

from ..errors import DivergedError, StabilityError


class ExudynSolverError(StabilityError):
    """Exudyn could not take a step (Newton failure)."""


class ExudynDiverged(ExudynSolverError, DivergedError):
    """The solution diverged (a displacement beyond the guard's bound, or a non-finite input)."""


class _Quiet:
    """Silence Exudyn's console output inside the block (Exudyn's switch is process-wide; restored after)."""

    def __init__(self, exu):
        self.config = exu.config

    def __enter__(self):
        self.before = self.config.printToConsole
        self.config.printToConsole = False

    def __exit__(self, *exc):
        self.config.printToConsole = self.before
        return False


def _settings(exu, dt: float, t_end: float, newton_tol: float = 1e-6, spectral_radius: float = 0.9):
    ss = exu.SimulationSettings()
    ss.solution.file.write = False  # text solution files make runs 4x slower
    ss.solution.sensors.active = False
    ss.solution.solverInformationFileName = ""
    for show in ("computationTime", "globalTimers", "statistics"):
        setattr(ss.show, show, False)
    ti = ss.timeIntegration
    ti.verboseMode = 0
    ti.verboseModeFile = 0
    ti.adaptiveStep = False
    ti.numberOfSteps = max(1, int(round(t_end / dt)))
    ti.endTime = ti.numberOfSteps * dt
    ti.newton.relativeTolerance = newton_tol  # the default 1e-8 stalls at round-off (docs/exudyn.md)
    ti.newton.absoluteTolerance = 1.0  # N (L2 norm of the residual); round-off floor ~0.1 N with EA = 1e11
    # modified Newton keeps its Jacobian until a step needs a second iteration, then refreshes it at once
    # (instead of after 8): the ANCF spans' Jacobian goes stale as they deflect (their bending-axial
    # coupling), a fresh one gives ~1.01 iterations a step instead of ~1.77 and a solution nearer the
    # fully converged one; it is cheap once the generic objects have analytic Jacobians (matrices_only)
    ti.newton.maxModifiedNewtonIterations = 0
    ti.generalizedAlpha.spectralRadius = spectral_radius
    ti.generalizedAlpha.computeInitialAccelerations = False  # massless wheel points; the start is in equilibrium
    ss.staticSolver.verboseMode = 0
    ss.staticSolver.newton.relativeTolerance = 1e-6
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    return ss


def matrices_only():
    """``jacobianUserFunction`` for an ``ObjectGenericODE2`` whose force vector does not depend on the state:
    the Jacobian is its stiffness and damping matrices alone (Exudyn adds them to what this returns, zero).
    Without it Exudyn differentiates the object numerically, one evaluation per coordinate and velocity:
    for the bridge's force object (all 4 x 251 node coordinates of Case 2) that was ~30 ms a Jacobian."""
    import exudyn as exu

    zero = exu.MatrixContainer()
    zero.SetWithSparseMatrixCSR(1, 1, [[0, 0, 0.0]], useDenseMatrix=False)

    def jacobian(mbs, t, itemNumber, q, q_t, fODE2, fODE2_t):
        return zero

    return jacobian


CHECK_EVERY = 8  # steps: Newton's convergence test on every 8th step only (NewtonCheck)


class NewtonCheck:
    """Skip the residual Exudyn's Newton evaluates only to test convergence, on all but every ``every``-th step.

    A modified-Newton step evaluates the residual r0 at the predictor, solves once with the kept
    Jacobian, and evaluates r1 after the update to test r1 / r0 <= tolerance; with a fresh
    Jacobian the model is so nearly linear that the first iteration passes the test on ~99 % of
    steps (1.01 iterations a step), so r1 costs a whole residual (the 250 cable elements, the
    connectors: ~45 % of a Case 2 step) to learn what is nearly always known. Here that
    evaluation runs on every ``every``-th step only: such a step takes Exudyn's whole test and
    iterates as long as it needs, its failure refreshing the Jacobian as before
    (``maxModifiedNewtonIterations = 0``); the steps between are accepted after their one
    iteration. The Jacobian goes stale gradually (the cables' axial force), so what changes is
    that a refresh may come up to ``every - 1`` steps later: Case 2 (2000 steps) against fully
    converged full Newton, the accelerations 1.64e-4 of their peak off with the test on every
    step, 1.55e-4 on every 8th (docs/performance.md).

    Only for a model whose items have no discontinuous iteration (no contact objects): Exudyn 1.13
    calls the PostNewton user function whenever a residual user function is set, and this one
    reports no discontinuity.
    """

    def __init__(self, solver, mbs, every: int = CHECK_EVERY):
        self.solver, self.mbs, self.every = solver, mbs, max(1, int(every))
        self.calls, self.skipping, self.untested = 0, False, 0  # untested: steps accepted without the test
        solver.SetUserFunctionPostNewton(mbs, lambda solver, mbs, ss: 0.0)

    def begin(self, k: int) -> None:
        """Before step ``k`` (from 1): test convergence on this step or not."""
        self.calls = 0
        skip = k % self.every != 0
        if skip != self.skipping:
            self.solver.SetUserFunctionComputeNewtonResidual(self.mbs, self._residual if skip else None)
            self.skipping = skip

    def _residual(self, solver, mbs, ss) -> float:
        """Exudyn's residual on the first call of a step; zero (converged) on the second, untested."""
        self.calls += 1
        if self.calls > 1:
            self.untested += 1
            return 0.0
        solver.SetUserFunctionComputeNewtonResidual(mbs, None)  # else Exudyn calls this function back
        r = solver.ComputeNewtonResidual(mbs, ss)
        solver.SetUserFunctionComputeNewtonResidual(mbs, self._residual)
        return r
