"""Scoring, apart from the pipeline: a simulated run against its truth (:mod:`.simulated`), CLEAR MOT on the
leg_tracker benchmark bags (:mod:`.benchmark`), the shoe detector per frame (:mod:`.vision`)."""
