"""Models that need Python code, as opposed to the model files of ``problems/models/``: the
aeroelastic vehicle family (:mod:`.aeroelastic`, registered as the ``ffad_opt.models`` plug-in
``ffad``) and the reference cases' initial states, gains and simulated records
(:mod:`.reference_cases`)."""
