"""The world: the plants (2.2)/(2.3) (``plant``), the truth wind (``wind``: grid, forecast,
stochastic field), tracking and TW crossings (``tracking``), and the forecast airspeed check
(``airspeed``)."""
