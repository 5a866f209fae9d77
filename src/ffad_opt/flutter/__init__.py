"""Flutter boundary of the FFAD: eigenvalue root problem on the re-trimmed aeroelastic model.

At each airspeed ``V`` and altitude ``h`` the vehicle is trimmed in level flight and linearised
(the paper's 10-state Eqn 7 form, :mod:`ffad_opt.linearize`); optionally elastic modes are
truncated or residualized (:mod:`ffad_opt.reduce`, Eqns 11-13).  A *flutter point* is an
airspeed at which an eigenvalue branch of that A(V, h) crosses the imaginary axis from the left
(stable) to the right half plane; its frequency is the imaginary part there.

How a crossing is found (root problem, not a scan)
    1. **Bracket**: a coarse airspeed sweep (default 10 speeds in the range, plus a low
       "genesis" speed), eigen-decomposed with numpy and *tracked* speed to speed by
       eigenvector correlation (MAC, with eigenvalue distance as a tie-break; an interval whose
       assignment is ambiguous between branches of different genesis is subdivided).  A sign
       change of the real part along a tracked branch brackets a crossing.
    2. **Newton on the augmented eigenproblem**: the unknowns are the trim variables
       ``z`` (alpha, elevator, thrust coefficient, static eta1..3), the airspeed ``V``, the
       frequency ``omega`` and the complex eigenvector ``phi``; the equations are the six trim
       equations ``R(z, V, h) = 0``, ``(A(z, V, h) - i omega I) phi = 0`` (real and imaginary
       parts) and the normalisation ``c^H phi = 1``.  Eliminating ``z`` from the first block is
       exactly "A(V) re-trimmed at every speed", so the Newton matrix carries the total
       derivative dA/dV *including the re-trim*; all derivatives are exact CasADi SX
       Jacobians (one buffered call per Newton step).  Converged when the airspeed step is
       below 1e-8 ft/s (quadratic convergence: the error after that step is far smaller).
    3. **Continuation in altitude**: from one altitude to the next, each crossing is predicted
       along the tangent ``dy/dh = -J^-1 dF/dh`` (same Newton solve, a second right-hand side)
       plus the curvature from the previous altitude, and corrected by Newton, typically in 2
       steps.  The numbers of unstable eigenvalues at the two ends of the speed range are then
       checked for all continued altitudes in one batched evaluation: the first altitude where
       a count changed (a crossing entered or left the range), where Newton failed, or where a
       branch changed identity (MAC < 0.8 with the prediction) is re-swept and the continuation
       restarted from there (``resweep="always"`` sweeps every altitude).

Branch names (genesis modes)
    Each branch is named after the mode it starts from at low dynamic pressure: the
    free-vibration modes ``eta1`` (1st bending, 34.6 rad/s), ``eta2`` (1st torsion,
    117.8 rad/s), ``eta3`` (2nd bending, 145.6 rad/s), or the rigid-body ``short-period`` and
    ``phugoid``.  At the genesis speed (25 ft/s equivalent airspeed, or the lower end of the
    range if lower) the eigenvectors are assigned to reference vectors by MAC: the
    free-vibration eigenvectors of each mode's own 2x2 block, and the eigenvectors of the
    rigid-body 4x4 block (larger |lambda| pair short period, smaller phugoid).  From there the
    names follow the branches by eigenvector correlation, never by sorting on frequency.

Phugoid crossings are not flutter: the branch is ignored unless ``include_phugoid=True``.
Crossings back into stability are reported separately (``restabilizations``).  A branch already
unstable at the lower end of the speed range (its onset is at or below it, not in the range) is
a result too: a :class:`RangeLimitState` in ``range_limits`` ("unstable at lower range limit",
or "unstable over the whole range" when it has no crossing in the range), with a warning.  With modes
residualized, the speed where their stiffness block is singular (their quasi-static
divergence; an eigenvalue of the reduced model passes through infinity) is reported under
``singularities`` and never taken for a crossing.

Modules (one concept each)
    :mod:`.inputs` parsing of modes, altitudes and the speed range; :mod:`.results`
    :class:`FlutterPoint` and :class:`BoundaryResult`; :mod:`.model` the trimmed ``A(V, h)``,
    the symbolic reduction and the augmented eigenproblem; :mod:`.tracking` MAC, genesis names
    and speed sweeps; :mod:`.solver` Newton, continuation in altitude and
    :class:`FlutterSolver`; :mod:`.plots` V-g-f and root-locus figures (matplotlib, imported
    only when plotting).

Units: ft/s and ft inside; speeds are reported in ft/s, KTAS and KEAS
(``KEAS = KTAS sqrt(sigma)``), frequencies in rad/s and Hz.
"""
from __future__ import annotations

from .inputs import DEFAULT_SPEED_RANGE_KT, DEFAULT_SWEEP_POINTS, parse_altitudes, parse_modes, parse_speed_range
from .model import MODE_NAMES, MODE_NUMBERS, NZ, TRIM_ITERATIONS, FlutterModel, model_description, reduce_symbolic
from .results import BoundaryResult, FlutterPoint, RangeLimitState
from .solver import BRANCH_NAMES, V_TOL_FPS, FlutterSolver, flutter_boundary, growth_slope, newton
from .tracking import GENESIS_EAS_FPS, Sweep, genesis_labels, mac, mac_pair, sweep

__all__ = [
    "BRANCH_NAMES", "DEFAULT_SPEED_RANGE_KT", "DEFAULT_SWEEP_POINTS", "GENESIS_EAS_FPS", "MODE_NAMES",
    "MODE_NUMBERS", "NZ", "TRIM_ITERATIONS", "V_TOL_FPS",
    "BoundaryResult", "FlutterModel", "FlutterPoint", "FlutterSolver", "RangeLimitState", "Sweep",
    "flutter_boundary", "genesis_labels", "growth_slope", "mac", "mac_pair", "model_description",
    "newton", "parse_altitudes", "parse_modes", "parse_speed_range", "reduce_symbolic", "sweep",
]
