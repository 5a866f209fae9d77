"""Stabilized output error (``--method stabilized``): output error whose simulation is
corrected by a fixed output-feedback gain (the filter-error recursion of
:mod:`ffad_opt.identify.methods.filter_error.recursion`) so an unstable plant can be
identified; estimate and runner in :mod:`.estimate`."""
