"""Multiple shooting (``--method multiple-shooting``): the record cut into intervals with
their own start states and continuity constraints; the estimate with the R relaxation around
IPOPT (:mod:`.estimate`) and its NLP with per-interval exact derivative blocks (:mod:`.nlp`)."""
