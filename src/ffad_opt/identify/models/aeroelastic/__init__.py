"""The aeroelastic vehicle family (FFAD, Geri / mAEWing1 and their vehicle files) as an
identification model: the nonlinear rigid+elastic model, its substepped simulator and log
reader (:mod:`.family`), a problem from a log, problem file and options (:mod:`.problem`), the
gust process noise (:mod:`.noise`), the timing elements (:mod:`.timing`), the linear model about
a trim (:mod:`.linear`, problem model ``vehicle-linear``) and the plug-in entry
(:mod:`.plugin`)."""
