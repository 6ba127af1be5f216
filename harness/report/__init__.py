"""Reports of verification runs: the run records, the HTML page, JUnit, and the exporters.
"""

__all__: list[str] = []
