"""Equation error: least-squares regression of the state derivatives on the measured states
and inputs, for start values of the other methods and :func:`~.estimate.robust_estimate`
(regression start, then output error); in :mod:`.estimate`."""
