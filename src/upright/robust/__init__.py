"""robust: how close to falling — the loop's margins at the plant input, Monte Carlo over a
config's uncertain parameters, and survival maps (pushes, initial states, two-parameter grids).

Imported only by the commands that use it (``upright design``'s margins, ``upright robust``)."""
