"""The truth wind field: RAP-like forecast grid plus the correlated stochastic field (Sec. 2.4)."""

from fleet.world.wind.forecast import Forecast, JetParams, synthetic_forecast
from fleet.world.wind.grid import WindGrid
from fleet.world.wind.stochastic import THESIS, StochasticField, StochasticParams
from fleet.world.wind.truth import TruthWind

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
