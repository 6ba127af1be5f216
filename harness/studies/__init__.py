"""Studies: the runner (run, check, continue), verify, Monte-Carlo with its store and
executors (local sandboxes, Dask), region searches, locks and progress.
"""

__all__: list[str] = []
