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
