"""The truth wind field: RAP-like forecast grid plus the correlated stochastic field (Sec. 2.4)."""

from fleet.wind.forecast import Forecast, JetParams, synthetic_forecast
from fleet.wind.grid import WindGrid
from fleet.wind.stochastic import THESIS, StochasticField, StochasticParams
from fleet.wind.truth import TruthWind

__all__ = [
    "THESIS",
    "Forecast",
    "JetParams",
    "StochasticField",
    "StochasticParams",
    "TruthWind",
    "WindGrid",
    "synthetic_forecast",
]
