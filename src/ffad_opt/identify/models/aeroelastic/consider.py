"""Consider covariance of a joint identification of the aeroelastic vehicle family: ``D = d
theta_hat / d c`` of the estimates to the vehicle parameters ``c`` with a prior that were held
fixed, from the information matrix of the same FFAD logs with them free
(:func:`ffad_opt.identify.core.consider.information_matrix`, where the method and its
references are).  The model-generic names are re-exported here (the old module
``ffad_opt.identify.consider`` resolves to this one for one release)."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ...core.consider import ConsiderSensitivity, considered_names, information_matrix
from .problem import identify_ffad_logs

__all__ = ["ConsiderSensitivity", "considered_names", "information_matrix", "consider_sensitivity"]


def consider_sensitivity(ident, logs, vehicle, free: Sequence[str], considered: Sequence[str],
                         identify_options: Mapping | None = None, simulators: dict | None = None
                         ) -> ConsiderSensitivity | None:
    """:class:`ConsiderSensitivity` of the joint FFAD identification ``ident``
    (:class:`~.problem.FFADLogsIdentification` from ``logs`` with ``free`` and the
    ``identify_options`` it was made with) for the ``considered`` parameters (at their
    ``vehicle`` values, priors ``vehicle.priors``); None when there are none."""
    considered = tuple(considered)
    if not considered:
        return None
    free = tuple(free)
    res = ident.result
    at = {**dict(zip(res.names, map(float, res.values))), **{c: float(vehicle.params[c]) for c in considered}}
    opts = {k: v for k, v in dict(identify_options or {}).items() if k not in ("max_iter", "tol", "optimizer")}
    names, M = identify_ffad_logs(logs, vehicle, free=free + considered, simulators=simulators,
                                  information_at=at, information_R=res.R, **opts)
    names = list(names)
    ic = [names.index(c) for c in considered]
    it = [i for i in range(len(names)) if i not in set(ic)]
    Mtt, Mtc = M[np.ix_(it, it)], M[np.ix_(it, ic)]
    try:
        D = -np.linalg.solve(Mtt, Mtc)
    except np.linalg.LinAlgError:
        D = -np.linalg.lstsq(Mtt, Mtc, rcond=None)[0]
    vfree = tuple(f for f in free if f in vehicle.params)   # timing elements are not flutter parameters
    rows = [it.index(names.index(f)) for f in vfree]
    pri = dict(vehicle.priors)
    return ConsiderSensitivity(vfree, considered, np.array([float(pri[c]) for c in considered]), D[rows, :],
                               {c: dict(vehicle.prior_sources).get(c, "") for c in considered})
