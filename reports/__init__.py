"""covins.reports: rendering of results (figures, tables, HTML).

Installed as ``covins.reports`` (the folder is ``reports/`` in the
repository). matplotlib is imported only inside the functions that draw.
"""
