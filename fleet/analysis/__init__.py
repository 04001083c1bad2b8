"""Results: separation (``separation``), the analysis of a log (``analyze``), summaries
(``summary``), the Monte Carlo validation (``montecarlo``) and the wind-model evaluation
(``wind_eval``)."""
