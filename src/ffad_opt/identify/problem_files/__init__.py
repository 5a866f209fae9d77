"""The problem-file reader: problem TOML files (:mod:`.problem`: ``load_problem``,
``run_problem``), their records, segments and method tables (:mod:`.data`, :mod:`.segments`,
:mod:`.records`, :mod:`.record_units`, :mod:`.conditioning`), overrides and runs
(:mod:`.options`), models as data -- the ``[model]`` table, its equation translator over an
``ast`` allow-list and its units (:mod:`.model_file`, :mod:`.expressions`,
:mod:`.model_units`) -- and what ``problem.model = NAME`` means: model files, then the
``ffad_opt.models`` entry-point plug-ins (:mod:`.model_registry`)."""
