"""covins.montecarlo: the independent Monte Carlo simulator (SOFE-class).

Installed as ``covins.montecarlo`` (the folder is ``montecarlo/`` in the
repository). Empty until the Monte Carlo issue lands.
"""
