"""The estimation core every method and model shares: the output-error model
(:mod:`.model`), RK4 steps and exact sensitivities (:mod:`.sensitivity`), whole-record
simulators (:mod:`.simulator`, :mod:`.linear_simulator`) and their compiled C drivers
(:mod:`.native`), the problem of one estimation (:mod:`.oeproblem`), the estimation-problem
protocol the engine iterates on and several records in one estimate (:mod:`.protocol`,
:mod:`.segments`), the Gauss-Newton / Levenberg-Marquardt engine (:mod:`.engine`), Cramer-Rao
statistics, consider covariance, residual diagnostics, fit quality and the adequacy verdict
(:mod:`.statistics`, :mod:`.consider`, :mod:`.diagnostics`, :mod:`.fit_quality`,
:mod:`.adequacy`), unstable-plant checks (:mod:`.stability`), and the result types, report and
figures (:mod:`.results`, :mod:`.report`, :mod:`.plots`).  Nothing here knows a particular
vehicle, method option table or problem-file syntax."""
