"""Output error (``--method oem``), the plain maximum-likelihood estimate of the estimation
core on the output-error problem of the data, with the unstable-plant warnings; its runner is
:func:`.estimate.run_oem`."""
