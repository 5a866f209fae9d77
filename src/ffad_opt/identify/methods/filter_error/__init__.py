"""Filter error (``--method fem``), the one room of the filter-error method: the estimate and
its runner (:mod:`.estimate`), construction of a one-record problem (:mod:`.setup`), the
filter problem with process-noise variances in theta and the steady-state gain
(:mod:`.problem`), the R relaxation and the ``diag(K C) <= 1`` safeguard shared by both hosts
through the explicit :class:`~.relaxation.FilterHost` protocol (:mod:`.relaxation`), the
output-corrected recursion (:mod:`.recursion`, also used by the stabilized method) and its
compiled loop (:mod:`.native`), the Riccati solver (:mod:`.riccati`), several records
(:mod:`.segments`)."""
